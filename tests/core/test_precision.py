"""The link fit's spread from the measured noise (flexarm_core/identify/precision.py) and the gate built on it.

The formula is checked against a Monte Carlo over noise draws on an exact synthetic link
(independent of it: it only needs the least-squares fit each draw gives); the gate on a
run of the trust bench that today's acceptance gets wrong.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexarm_core import apply_overrides, omega0_from_tip_mass, scenario_config, simulate
from flexarm_core.config.params import EstimatorParams
from flexarm_core.identify.acceptance import Judged, Verdict, explain
from flexarm_core.identify.precision import FitNoise, fit_variance, noise_variance, precise, relative_sd
from flexarm_core.identify.residual import LinkFilter, LinkFit
from tests.unheld import payload_unheld

H = 2e-3  # s, the default sample time
N_OVER_C = 50.0 / 1.6  # rad/(N m): the default gear ratio over the stiffness
W0 = 60.0  # rad/s: a stiff arm, where the spread matters


Sines = tuple[tuple[float, float, float], ...]  # (amplitude [N m], frequency [rad/s], phase [rad]) each
TWO_SINES: Sines = ((1e-3, 15.0, 0.0), (6e-4, 45.0, 0.7))


def _window(
    noise: np.ndarray, *, sines: Sines = TWO_SINES, w0: float = W0, warmup: int = 200
) -> tuple[float, float, float, float]:
    """(fit w^2, predicted var(w^2), measured sigma^2, true w^2) over samples warmup.. of an exact link.

    The torque is a sum of sines; xi = -w0^2 (n/c) sum B sin(w t + p) / w^2 then obeys
    xi'' = w0^2 (n/c) Gamma exactly, and theta_m = xi + (n/c) Gamma. Only the measured torque
    carries ``noise``.
    """
    n = noise.size
    t = np.arange(n) * H
    gamma = sum(b * np.sin(w * t + p) for b, w, p in sines)
    xi = -w0 * w0 * N_OVER_C * sum(b * np.sin(w * t + p) / w**2 for b, w, p in sines)
    theta_m = xi + N_OVER_C * gamma
    measured = gamma + noise
    link, fit, spread = LinkFilter(n_over_c=N_OVER_C, sample_time=H), LinkFit(sample_time=H), FitNoise(sample_time=H)
    for k in range(n):
        link.step(float(theta_m[k]), float(measured[k]))
        if k == warmup:
            fit.reset()
            spread.reset()
        if k >= warmup:
            fit.add(link.accel, link.phi)
            spread.take(link.phi, float(measured[k]))
        else:
            spread.skip(float(measured[k]))
    ap, pp = fit.projected()
    samples = n - warmup
    w_sq = ap / pp
    var = fit_variance(spread, samples=samples, w_sq=w_sq, s_pp=pp, n_over_c=N_OVER_C)
    return w_sq, var, noise_variance(spread.s_g2, samples), w0 * w0


@pytest.mark.parametrize(
    ("sines", "w0", "sigma", "tolerance"),
    [
        # two sines away from w0 (15 and 45 rad/s at 60), 2x the default noise (1/50 of the torque):
        # 15 % = 3 sigma of the Monte Carlo's std (1/sqrt(2 x 400) = 3.5 %) plus the window's edges
        (TWO_SINES, W0, 2e-5, 0.15),
        # the link ringing at w0 itself (the rest after a move), the default noise: (s^2 + w0^2) annihilates
        # the window's inside, the error comes from its edges; the spread without the ring-out came out 13x
        # too small here. 20 % = the Monte Carlo's 11 % plus the start modes' projection the formula leaves
        # out (12 % below the exact first-order spread for this signal, by explicit convolution)
        (((1e-4, 24.0, 0.3),), 24.0, 1e-5, 0.20),
    ],
)
def test_the_predicted_spread_matches_a_monte_carlo_over_noise_draws(
    sines: Sines, w0: float, sigma: float, tolerance: float
) -> None:
    """400 draws of white noise: the std of the fitted w^2 over the draws against the formula's (mean
    predicted variance), the noise measured from second differences, and no bias from the noise."""
    rng = np.random.default_rng(7)
    fits, variances, sigmas = [], [], []
    for _ in range(400):
        w_sq, var, s2, _ = _window(sigma * rng.standard_normal(600), sines=sines, w0=w0)
        fits.append(w_sq)
        variances.append(var)
        sigmas.append(s2)
    empirical = float(np.std(fits, ddof=1))
    predicted = math.sqrt(float(np.mean(variances)))
    assert predicted == pytest.approx(empirical, rel=tolerance), (predicted, empirical)
    # the noise measured by second differences: the sines' own second differences add (w Ts)^4 of their
    # amplitude (at most 3e-4 of 6e-4 N m, 1e-2 of sigma, 1e-4 in sigma^2): within 5 % of sigma^2 (400
    # samples of each draw, averaged over draws)
    assert float(np.mean(sigmas)) == pytest.approx(sigma * sigma, rel=0.05)
    # and the noise adds no bias beyond 3 standard errors of the mean fit, from the noise-free fit (which
    # the half-sample derivative puts up to 0.13 % above w0^2, residual.py's discretisation)
    clean = _window(np.zeros(600), sines=sines, w0=w0)[0]
    assert abs(float(np.mean(fits)) - clean) <= 3.0 * empirical / math.sqrt(400.0)


def test_noise_free_data_are_precise_and_the_gate_compares_squares() -> None:
    w_sq, var, s2, _ = _window(np.zeros(600))
    # the sines' own second differences only: 0.5 % of the 2x noise's sigma^2, a spread of 5e-5
    assert s2 < 0.01 * (2e-5) ** 2 and relative_sd(var, w_sq) < 1e-4
    assert relative_sd(4.0 * 0.01**2 * 100.0**2, 100.0) == pytest.approx(0.01)
    assert precise(4.0 * 0.01**2 * 100.0**2, 100.0, limit=0.01)
    assert not precise(4.0 * 0.0101**2 * 100.0**2, 100.0, limit=0.01)
    assert not precise(math.nan, 100.0, limit=0.01) and not precise(1.0, 0.0, limit=0.01)
    assert precise(math.nan, 0.0, limit=0.0)  # 0 = off: no judgement


def _trust_run(max_sd: float) -> tuple[float, float, list[dict[str, object]]]:
    """Run 18 of bench_trust's 2x-noise cell without a payload change (seed 18, tip mass 18 of 200 on its
    log grid: true omega0 58.5 rad/s), the first controller tuned at 14.115 rad/s (the lowest tuning stable on
    every arm of the tip-mass range, where guess 9 loses control of this one), the freeze at Delta with a 0.5 s
    settle extension, the reference not re-planned: main accepted 59.72 rad/s there, +2.0 % off, settled and
    agreeing with the fit within 1 %."""
    masses = np.geomspace(0.001, 1.0, 200)
    cfg = payload_unheld({
        "plant.tip_mass": float(masses[18]), "sensors.torque_noise_std": 2e-5, "run.duration": 10.0,
        "payload.change_time": None, "controller.omega0_initial": 14.115026453435972,
        "controller.replan": False, "controller.provisional_start": 0.0, "estimator.early_update": False,
        "estimator.settle_extension": 0.5, "estimator.max_sd": max_sd, "run.known_shadow_max": 0.0,
    })  # fmt: skip
    truth = omega0_from_tip_mass(cfg.plant.tip_mass, stiffness=cfg.plant.stiffness, length=cfg.plant.length)
    s = simulate(cfg, seed=18).summary
    return truth, float(s["omega0_final"]), list(s["identifications"])


def test_a_settled_estimate_the_data_do_not_pin_down_is_refused() -> None:
    """Issue 9: the identification accepted 2 % off is now not accepted (settled but imprecise through its
    extension, it ends at the extension's end, where it had also stopped being settled), and no
    identification of the run is accepted more than 2 % off."""
    truth, final, idents = _trust_run(0.01)
    assert not idents[0]["accepted"] and idents[0]["verdict"] in ("imprecise", "not_settled"), idents[0]
    for ident in idents:
        if ident["accepted"]:
            assert abs(float(ident["omega0_estimate"]) / truth - 1.0) <= 0.02, ident  # type: ignore[arg-type]
    off = abs(final / truth - 1.0)
    assert off <= 0.02 or not any(i["accepted"] for i in idents), (final, truth)


def test_the_gate_off_keeps_the_old_acceptance() -> None:
    """max_sd = 0 is today's rule: the same run accepts the first identification 2 % off (what main did)."""
    truth, _, idents = _trust_run(0.0)
    assert idents[0]["accepted"] and float(idents[0]["omega0_estimate"]) / truth - 1.0 > 0.02  # type: ignore[arg-type]


def test_an_imprecise_window_is_explained_with_its_spread_and_the_limit() -> None:
    params = dataclasses.replace(EstimatorParams(), max_sd=0.01)
    judged = Judged(params=params, value=59.72, band=(2.5, 81.6), excitation=1e-4, least_squares=59.75, sd=0.0129,
                    in_use=14.1)  # fmt: skip
    why = explain(Verdict.IMPRECISE, judged)
    assert "1.29%" in why and "estimator.max_sd = 1.00%" in why and "59.72" in why


@pytest.mark.parametrize(("index", "noise", "main_off"), [(24, 1e-5, 0.0226), (23, 2e-5, 0.0255)])
def test_the_defaults_wait_for_a_precise_window_where_main_accepted_an_early_update_off(
    index: int, noise: float, main_off: float
) -> None:
    """bench_trust with the defaults (guess 9, the payload-change scenario's early update), no payload
    change: main accepted the first identification 0.21-0.26 s into its window, ``main_off`` above the
    truth (52.7 and 53.7 rad/s, whose windows' spread was 1.1 and 1.7 %). With the defaults' max_sd and settle
    extension the run's identifications that are accepted are within 2 %, and one is. On the nominal reference:
    with the re-plan and provisional retunes this arm's windows end imprecise at 2x noise (none accepted)."""
    masses = np.geomspace(0.001, 1.0, 200)
    cfg = apply_overrides(scenario_config("payload-change"), {
        "plant.tip_mass": float(masses[index]), "sensors.torque_noise_std": noise, "run.duration": 10.0,
        "payload.change_time": None, "run.known_shadow_max": 0.0, "controller.replan": False,
        "controller.provisional_start": 0.0,
    })  # fmt: skip
    truth = omega0_from_tip_mass(cfg.plant.tip_mass, stiffness=cfg.plant.stiffness, length=cfg.plant.length)
    idents = simulate(cfg, seed=index).summary["identifications"]
    accepted = [float(i["omega0_estimate"]) for i in idents if i["accepted"]]
    assert accepted, idents
    for value in accepted:
        assert abs(value / truth - 1.0) <= 0.02 < main_off, (value, truth)


def test_a_fit_whose_s_pp_squared_underflows_has_no_precision_and_does_not_crash() -> None:
    """A random configuration's window that barely moved had S_pp = 1.55e-254 > 0: S_pp^2 underflows to 0 and the
    float division raised ZeroDivisionError at the run's end (its failure reason). It is NaN, as on arrays."""
    noise = FitNoise(sample_time=H)
    for k in range(60):  # some noise measured, so only the denominator is degenerate
        noise.take(1e-3 * math.sin(k), 1e-3 * math.cos(3 * k))
    assert math.isnan(fit_variance(noise, 50, 5849.39, 1.5547653213734094e-254, N_OVER_C))
    batch = fit_variance(noise, 50, np.array([5849.39]), np.array([1.5547653213734094e-254]), N_OVER_C)
    assert np.isnan(batch).all()

"""The residual monitor's standard error: the strain gauge's noise through the link equation, correlated.

The monitor judged a mismatch against the fit's unexplained residual as if its samples were
independent. On stiff arms the gauge's noise enters the fit through ``omega0^2 phi``, low-passed by F
and correlated over ~0.1 s (twice the monitor's window), so that standard error was 5x too small at
72 rad/s and the right omega0 looked 5 standard errors off in 30 % of the judged samples: the monitor
re-identified arms whose omega0 was right (bench/RESULTS.md, Trust: 'misfires' at 2x noise).
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import Config, apply_overrides, omega0_from_tip_mass, scenario_config, simulate, tip_mass_from_omega0
from flexarm_core.identify.precision import FitNoise, noise_variance
from flexarm_core.identify.residual import LinkFilter
from flexarm_core.identify.running_fit import RunningFit
from tests.mechanisms_on import with_mechanisms

H = 2e-3  # s: the default sample time
NOISE = 2.0 * Config().sensors.torque_noise_std  # N m: 2x, where the misfires were found


def test_weighted_noise_sums_equal_the_explicitly_weighted_window() -> None:
    """FitNoise with ``decay`` lam after K samples holds the sums of a fresh window over
    ``lam^(K-k) phi_k`` (the weights of the monitor's running fit), computed here from scratch by the
    rectangular FitNoise (tests/core/test_precision.py checks that one against a Monte Carlo), and
    ``s_g2`` is the lam-weighted sum of the squared second differences. rtol 1e-9: the recursion and
    the direct sum round differently over 400 samples (each ~1e-16 relative), nothing more."""
    rng = np.random.default_rng(3)
    lam, K = 0.96, 400
    phi = 0.01 * np.sin(0.05 * np.arange(K)) + 1e-4 * rng.standard_normal(K)
    gamma = 3e-4 * phi + 1e-5 * rng.standard_normal(K)
    weighted = FitNoise(sample_time=H, decay=lam)
    for p, g in zip(phi, gamma, strict=True):
        weighted.take(float(p), float(g))
    direct = FitNoise(sample_time=H)
    w = lam ** np.arange(K - 1, -1, -1.0)
    for p, g in zip(w * phi, gamma, strict=True):
        direct.take(float(p), float(g))
    for w_sq in (25.0, 5200.0):  # a soft and a stiff arm's omega0^2: the sums enter with weights 1, w^2, w^4
        assert weighted.energy(w_sq) == pytest.approx(direct.energy(w_sq), rel=1e-9)
    d2 = np.diff(np.concatenate(([gamma[0], gamma[0]], gamma)), 2)  # the first sample's history is itself
    assert weighted.s_g2 == pytest.approx(float(np.sum(w * d2 * d2)), rel=1e-9)


def _known_loop_columns(omega0: float, seeds: int) -> tuple[Config, list[dict[str, np.ndarray]]]:
    """Measured theta_m and gamma_coup of the payload-change scenario's moves (no change)
    under the loop that knows omega0, at 2x noise, for ``seeds`` seeds."""
    mass = tip_mass_from_omega0(omega0)
    config = apply_overrides(scenario_config("payload-change"), {
        "plant.tip_mass": mass, "controller.omega0_initial": omega0, "controller.adapt": False,
        "sensors.torque_noise_std": NOISE, "run.duration": 6.0, "payload.change_time": None,
        "estimator.auto_reidentify": False, "run.known_shadow_max": 0.0,
        "controller.replan": False, "controller.provisional_start": 0.0,  # no adaptation: nothing to re-plan
    })  # fmt: skip
    assert omega0_from_tip_mass(mass) == pytest.approx(omega0, rel=1e-9)
    return config, [simulate(config, seed=s).columns for s in range(seeds)]


@pytest.mark.parametrize("omega0", [5.66, 72.1])
def test_the_monitors_standard_error_matches_a_monte_carlo(omega0: float) -> None:
    """Over 24 seeds of the same run, the spread of the running fit at each sample the monitor judges
    against the standard error it reports.

    Measured: median ratio 0.96-1.05 from 5.7 to 72 rad/s with the gauge noise model, 4.96 at 72 rad/s
    with the unexplained residual alone (today's main), 0.66 at 5.7 rad/s (where that one is larger and
    the model's is not used). Bound [0.7, 1.4]: the spread of 24 seeds' standard deviation is
    1/sqrt(2 * 23) = 15 % per sample, and the median over ~1500 samples is far tighter; a 5x error fails."""
    config, runs = _known_loop_columns(omega0, 24)
    n_over_c = config.plant.gear_ratio / config.plant.stiffness
    est = config.estimator
    fits, ses = [], []
    for c in runs:
        link = LinkFilter(n_over_c=n_over_c, sample_time=H)
        running = RunningFit(window=est.residual_window, sample_time=H, n_over_c=n_over_c)
        fit, se = np.full(c["t"].size, np.nan), np.full(c["t"].size, np.nan)
        for k, (theta_m, gamma) in enumerate(zip(c["theta_m"], c["gamma_coup"], strict=True)):
            link.step(float(theta_m), float(gamma))
            running.accumulate(link.accel, link.phi, float(gamma))
            if not running.quiet(est.residual_min_accel):  # where the monitor judges
                fit[k] = running.s_ap / running.s_pp
                se[k] = running.statistics(omega0)[2]
        fits.append(fit)
        ses.append(se)
    f, s = np.array(fits), np.array(ses)
    every = np.isfinite(f).all(axis=0) & np.isfinite(s).all(axis=0)
    assert every.sum() > 500  # the moves give ~1500 samples judged in every seed
    ratio = np.std(f[:, every], axis=0, ddof=1) / np.mean(s[:, every], axis=0)
    assert 0.7 < float(np.median(ratio)) < 1.4, float(np.median(ratio))


def test_the_noise_of_the_running_fit_is_the_gauges() -> None:
    """At rest (no motion, theta_m fixed) the running fit's measured noise variance is the gauge's sigma^2:
    the weighted second differences over 6 (E (v_k - 2 v_(k-1) + v_(k-2))^2 = 6 sigma^2 for white v).
    rtol 0.15: ~2000 effective samples of a chi-square at the end of 5000 (weights (1 - alpha)^k over
    the last ~50): the estimate's own spread is sqrt(2/50) ~ 20 % at one sample, so the test averages
    the last 2000 samples' estimates."""
    rng = np.random.default_rng(11)
    sigma = NOISE
    running = RunningFit(window=Config().estimator.residual_window, sample_time=H, n_over_c=50.0 / 1.6)
    estimates = []
    for k in range(5000):
        running.accumulate(0.0, 0.0, float(sigma * rng.standard_normal()))
        if k >= 3000:
            estimates.append(noise_variance(running.noise.s_g2, running.samples))
    assert float(np.mean(estimates)) == pytest.approx(sigma * sigma, rel=0.15)


# The trust bench's runs that misfired on today's main (bench_trust.py's grid: run i has seed i and tip
# mass i of 200 log-spaced over the allowed range): svf-ls at 2x noise, the payload-change scenario's moves
# (then held for a probe), no payload change. Each accepted a right omega0 (within 0.2 %) in its first 0.25 s,
# and then the monitor fired on noise at the start or the end of a move (ratio 0.20-0.23, "significance"
# 8-11). On the nominal reference: with the defaults' re-plan and provisional retunes the windows of these
# stiff arms (58-72 rad/s) end imprecise at 2x noise, so no omega0 is accepted for the monitor to judge.
MISFIRED = (1, 6, 7, 14)


@pytest.mark.parametrize("run", MISFIRED)
def test_a_right_omega0_is_not_reidentified_on_noise(run: int) -> None:
    mass = float(np.geomspace(0.001, 1.0, 200)[run])
    config = apply_overrides(scenario_config("payload-change"), {
        "plant.tip_mass": mass, "estimator.method": "svf-ls", "estimator.auto_reidentify": True,
        "sensors.torque_noise_std": NOISE, "run.duration": 10.0, "payload.change_time": None,
        "run.known_shadow_max": 0.0, "controller.replan": False, "controller.provisional_start": 0.0,
    })  # fmt: skip
    truth = omega0_from_tip_mass(mass)
    idents = simulate(config, seed=run).summary["identifications"]
    right = [i for i in idents if i["accepted"] and abs(i["omega0_estimate"] / truth - 1.0) <= 0.02]
    assert right, idents  # the premise: the run identified its arm
    after = [i for i in idents if i["t_start"] > right[0]["t_update"] and i["reason"] == "residual"]
    assert not after, after


# The paper's first experiment with its settle extension (0.5 s) and the tip mass doubled at 0.2 s, inside the first
# window: that window's estimate settled on the arm before the change (15.2 rad/s) and was accepted at 0.7 s,
# 0.5 s after the change, 2x off the 7.6 rad/s arm, though the latest data fitted the new arm. The acceptance
# now refuses it (verdict changed) and the monitor's re-identification finds the new arm.
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_an_estimate_the_latest_data_contradict_is_not_accepted(seed: int) -> None:
    config = apply_overrides(with_mechanisms("paper-exp1"), {
        "estimator.settle_extension": 0.5, "run.duration": 3.0, "payload.change_time": 0.2,
        "payload.new_tip_mass": 0.11, "run.known_shadow_max": 0.0,
    })  # fmt: skip
    s = simulate(config, seed=seed).summary
    for ident in s["identifications"]:
        if ident["accepted"]:  # 2 %: issue 9's bound on an accepted estimate
            truth = ident["simulation_only"]["omega0_true"]
            assert abs(ident["omega0_estimate"] / truth - 1.0) <= 0.02, s["identifications"]
    first = s["identifications"][0]
    assert first["verdict"] == "changed" and "the latest data contradict" in first["failure"], first
    assert first["t_update"] > 0.2 + 0.15  # the running fit sees the change ~0.15 s after it
    truth_after = omega0_from_tip_mass(0.11)
    assert abs(s["omega0_final"] / truth_after - 1.0) <= 0.02, s["identifications"]

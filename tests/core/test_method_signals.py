"""The method's diagnostics in the record (issue 11, signal picker): the residual ratio and the
algebraic estimator's numerator and denominator, per sample, NaN where there are none.

The numerator and denominator are recomputed from the recorded theta_m and Gamma_coup by eqs
(11)-(16) with scipy (trapezoid integrals, F(s) by scipy's ZOH discretisation), independently of
flexarm_core.identify.estimator; the estimate must be their quotient. The residual ratio is checked
against the monitor's own sums and the residual_mismatch events it reports.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal
from scipy.integrate import cumulative_trapezoid

from flexarm_core import COLUMNS, RunSession, apply_overrides, scenario_config, simulate
from flexarm_core.identify.estimator import EstimatorStatus
from flexarm_core.identify.running_fit import too_little_motion


def _first_window(columns: dict[str, np.ndarray]) -> slice:
    """The samples of the first identification: from t = 0 to the first sample with no numerator."""
    idle = np.flatnonzero(~np.isfinite(columns["estimator_num"]))
    assert idle.size, "the first identification never ended"
    return slice(0, int(idle[0]))


def test_numerator_and_denominator_are_eqs_11_to_16_and_the_estimate_is_their_quotient() -> None:
    config = apply_overrides(scenario_config("paper-exp1"), {"run.duration": 1.5})
    result = simulate(config, seed=3)
    cols = result.columns
    assert set(COLUMNS) >= {"residual_ratio", "estimator_num", "estimator_den"}
    window = _first_window(cols)
    tau = cols["t"][window]  # the first identification starts at t = 0
    assert tau.size > 100  # Δ = 0.5 s at 2 ms, or an early update after the settle window
    plant, est = config.plant, config.estimator
    n_over_c = plant.gear_ratio / plant.stiffness
    gamma = cols["gamma_coup"][window]
    xi = cols["theta_m"][window] - n_over_c * gamma  # eq (4)
    n_e = tau**2 * xi - 4.0 * cumulative_trapezoid(tau * xi, tau, initial=0.0) + 2.0 * cumulative_trapezoid(
        cumulative_trapezoid(xi, tau, initial=0.0), tau, initial=0.0)
    d_e = cumulative_trapezoid(cumulative_trapezoid(tau**2 * gamma, tau, initial=0.0), tau, initial=0.0)
    wn, zeta, h = est.filter_wn, est.filter_zeta, config.run.sample_time
    b, a, _dt = signal.cont2discrete(([wn**2], [1.0, 2.0 * zeta * wn, wn**2]), h, method="zoh")
    # F's output at sample k holds the inputs up to k-1 (strictly proper: b[0] = 0), from rest at the restart
    num = plant.stiffness / plant.gear_ratio * signal.lfilter(np.ravel(b), a, n_e)
    den = signal.lfilter(np.ravel(b), a, d_e)
    # Rounding only: ~n = 750 sums of terms the size of the largest filtered term differ by at most
    # ~n eps = 750 * 1.1e-16 = 8e-14 of it (cumsum vs the running sums, lfilter vs the state form);
    # 1e-11 of the scale leaves two orders of margin and is far below any one-sample shift
    # (a step of tau moves num by ~1 % here).
    scale_n = float(np.max(np.abs(num)))
    scale_d = float(np.max(np.abs(den)))
    np.testing.assert_allclose(cols["estimator_num"][window], num, rtol=0.0, atol=1e-11 * scale_n)
    np.testing.assert_allclose(cols["estimator_den"][window], den, rtol=0.0, atol=1e-11 * scale_d)
    assert cols["estimator_num"][0] == 0.0 and cols["estimator_den"][0] == 0.0  # F at rest at the restart

    estimate = cols["omega0_estimate"][window]
    ready = np.isfinite(estimate)
    assert ready.sum() > 50
    # The estimate is sqrt(num / den), the same two IEEE operations on the same numbers: equal bit for bit.
    np.testing.assert_array_equal(estimate[ready], np.sqrt(cols["estimator_num"][window][ready]
                                                         / cols["estimator_den"][window][ready]))
    # Idle after the freeze: the estimate holds the frozen value, the quotient's parts are gaps.
    after = slice(window.stop, None)
    assert np.isnan(cols["estimator_num"][after]).all() and np.isnan(cols["estimator_den"][after]).all()
    assert result.summary["identifications"][0]["accepted"]


def test_the_residual_ratio_is_the_monitors_mismatch_where_it_judged_else_nan() -> None:
    config = apply_overrides(scenario_config("payload-change"), {"run.duration": 4.0})
    session = RunSession(config, seed=1)
    c = session.controller
    n = round(config.run.duration / config.run.sample_time)
    assert c.auto_reidentify
    judged = 0
    for _ in range(n):
        out = session.step()
        m, est = c.monitor.fit, c.estimator  # the running fit the monitor judges
        # the monitor judges only once the identification is over, from the sample after it ended
        ended_now = not est.running and math.isclose(est.t_frozen, out.t, rel_tol=0.0, abs_tol=1e-9)
        quiet = bool(too_little_motion(m.s_ap, m.s_pp, min_accel_sq=config.estimator.residual_min_accel**2))
        if est.running or ended_now or quiet:
            assert math.isnan(out.residual_ratio), out.t  # no judgement: a gap, not 0
            continue
        # recomputed from the monitor's own running sums: w_fit^2 / omega0^2 - 1
        expected = (m.s_ap / m.s_pp) / c.omega0**2 - 1.0
        assert out.residual_ratio == expected, out.t  # the same two operations: bit for bit
        judged += 1
    assert judged > 100
    cols = session.result().columns
    fired = [e.to_dict() for e in c.events if e.type == "residual_mismatch"]
    assert fired, "the payload change was not detected"
    for e in fired:  # the ratio the event reports is the recorded one at that sample
        k = int(np.argmin(np.abs(cols["t"] - e["t"])))
        assert cols["residual_ratio"][k] == e["ratio"]
    starts = [i.t_start for i in c.identifications]
    ends = [i.t_update for i in c.identifications]
    for t0, t1 in zip(starts, ends, strict=True):  # never judged while identifying
        inside = (cols["t"] > t0) & (cols["t"] < (t1 if t1 is not None else math.inf))
        assert np.isnan(cols["residual_ratio"][inside]).all()


def test_svf_ls_forms_no_quotient_its_parts_are_gaps() -> None:
    config = apply_overrides(scenario_config("paper-exp1"), {"run.duration": 1.0, "estimator.method": "svf-ls"})
    session = RunSession(config, seed=0)
    for _ in range(round(config.run.duration / config.run.sample_time)):
        session.step()
        assert session.controller.estimator.status in tuple(EstimatorStatus)
    cols = session.result().columns
    assert np.isnan(cols["estimator_num"]).all() and np.isnan(cols["estimator_den"]).all()
    assert np.isfinite(cols["omega0_estimate"]).any()  # the method did estimate

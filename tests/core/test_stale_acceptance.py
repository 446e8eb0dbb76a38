"""No acceptance on a window that a payload change cut: the latest data's doubt holds it.

bench_trust's payload-change cell (algebraic, 1x noise, run 16 of 200: a 1.74 g tip, omega0 60.6 rad/s,
doubled at 3.7 s to 42.9 rad/s) opened a window at the move of 3.0 s and accepted 59.83 rad/s at 3.746 s,
46 ms after the change: 40 % off the arm then. The window's fit (0.7 s of the arm before the change) and the
monitor's test on the last residual_window (6.9 % in omega0^2 at 4.7 standard errors, below its 5) let it
through; estimator.hold_significance holds it until the data tell.
"""

from __future__ import annotations

import math

import numpy as np

from flexarm_core import Config, apply_overrides, omega0_from_tip_mass, scenario_config, simulate
from flexarm_core.config.params import EstimatorParams
from flexarm_core.identify.running_fit import RunningFit, contradicts

TS = 2e-3  # s, the default sample time
CHANGE = 3.7  # s, the payload-change scenario's
TIP = float(np.geomspace(1e-3, 1.0, 200)[16])  # kg: bench_trust's run 16 of 200


def stale_case(**overrides: object) -> Config:
    """bench_trust's run 16 (seed 16) of the algebraic 1x payload-change cell, to 3.9 s (its rows to there)."""
    return apply_overrides(scenario_config("payload-change"), {
        "plant.tip_mass": TIP, "payload.new_tip_mass": 2.0 * TIP, "payload.change_time": CHANGE,
        "estimator.auto_reidentify": True, "run.duration": 3.9, "run.known_shadow_max": 0.0, **overrides,
    })  # fmt: skip


def _truth(t: float) -> float:
    return omega0_from_tip_mass(2.0 * TIP if t >= CHANGE else TIP)


def test_a_window_a_payload_change_cut_is_not_accepted() -> None:
    r = simulate(stale_case(), seed=16)
    idents = r.summary["identifications"]
    for d in idents:
        if d["accepted"]:  # what the trust table counts: within 2 % of the arm at the update
            assert abs(d["omega0_estimate"] / _truth(d["t_update"]) - 1.0) <= 0.02, d
    cut = [d for d in idents if d["t_start"] < CHANGE <= (d["t_update"] or math.inf)]
    assert [d["verdict"] for d in cut] == ["changed"], cut  # held, then the data contradicted it: failed
    assert cut[0]["t_update"] < CHANGE + 0.1  # and soon: the monitor judges from then on


def test_the_latest_datas_tests_on_a_batch_are_its_runs_one_by_one() -> None:
    """running_fit.contradicts on a batch's fit and on each member's floats: the same (contradicted, doubted)."""
    p = EstimatorParams()
    rng = np.random.default_rng(4)
    size, n = 6, 400
    t = np.arange(n) * TS
    w_true = np.array([60.0, 60.0, 60.0, 42.0, 30.0, 60.0])
    phi = np.sin(np.outer(t, np.full(size, 12.0))) * 0.01 + rng.normal(0.0, 1e-4, (n, size))
    phi[:, 5] = 0.0  # no motion: quiet, never judged
    accel = phi * w_true**2 + rng.normal(0.0, 2.0, phi.shape)
    gamma = rng.normal(0.0, 1e-5, phi.shape)
    # right; 3.3 % off in omega0^2 (beyond fit_tolerance, within residual_threshold: at most doubted); none;
    # 2x and 4x off in omega0^2 (contradicted); and a member without motion
    candidate = np.array([60.0, 59.0, math.nan, 60.0, 60.0, 60.0])
    batch = RunningFit(window=p.residual_window, sample_time=TS, n_over_c=0.1)
    batch.members(size)
    singles = [RunningFit(window=p.residual_window, sample_time=TS, n_over_c=0.1) for _ in range(size)]
    kw = {"min_accel": p.residual_min_accel, "threshold": p.residual_threshold,
          "significance": p.residual_significance, "tolerance": p.fit_tolerance, "hold": p.hold_significance}
    seen = set()
    for k in range(n):
        batch.accumulate(accel[k], phi[k], gamma[k])
        with np.errstate(divide="ignore", invalid="ignore"):
            both = contradicts(batch, candidate, **kw)
        for b, one in enumerate(singles):
            one.accumulate(float(accel[k, b]), float(phi[k, b]), float(gamma[k, b]))
            if one.quiet(p.residual_min_accel):  # the single run asks this first (floats must not divide by 0)
                assert not both[0][b] and not both[1][b], (k, b)
                continue
            c, d = contradicts(one, float(candidate[b]), **kw)
            assert (bool(c), bool(d)) == (bool(both[0][b]), bool(both[1][b])), (k, b)
            seen.add((bool(c), bool(d)))
    assert seen == {(False, False), (False, True), (True, True)}, seen  # contradicted, doubted only, neither

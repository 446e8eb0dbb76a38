"""Per-move and per-identification metrics (issue 9, finding 7).

Before: ``rms_tip_error_after_update`` averaged from the update to the end of the run (0.025 rad
for 2 s, 0.016 for 4 s, 0.010 for 10 s), and the payload-change summary's top-level
``omega0_true`` described the first identification (15.2) although the arm ended at 10.79 rad/s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_core import apply_overrides, scenario_config, simulate
from flexarm_core.config.params import TrajectoryParams
from flexarm_core.run.summary import SETTLE_BAND, SETTLE_WINDOW_S, move_dicts, moves_of, tip_figures

TS = 2e-3  # s


@pytest.mark.parametrize("seed", [0, 1])
def test_the_first_move_figures_do_not_depend_on_the_run_length(seed: int) -> None:
    base = scenario_config("paper-exp1")
    short = simulate(apply_overrides(base, {"run.duration": 2.0}), seed=seed).summary
    long = simulate(apply_overrides(base, {"run.duration": 10.0}), seed=seed).summary
    a, b = short["moves"][0], long["moves"][0]
    assert a["complete"] and b["complete"]  # the 2 s run holds the whole window [0, 1 + 1) s
    for key in ("rms_tip_error", "max_abs_tip_error", "settling_time", "overshoot"):
        # the same samples (same seed, same noise stream): equal up to summation order, ~1e-16 relative
        assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-15), key
    ia, ib = short["identifications"][0]["after_update"], long["identifications"][0]["after_update"]
    assert ia["t_to"] == ib["t_to"] == 2.0
    assert ia["rms_tip_error"] == pytest.approx(ib["rms_tip_error"], rel=1e-12)
    # the old figure, now labelled as such, does depend on it (issue 9: 0.025 rad for 2 s, 0.010 for 10 s)
    old_a = short["simulation_only"]["rms_tip_error_update_to_end"]
    old_b = long["simulation_only"]["rms_tip_error_update_to_end"]
    assert old_b < 0.6 * old_a


def test_payload_change_reports_the_final_omega0_true_and_used() -> None:
    r = simulate(scenario_config("payload-change"), seed=0)
    s = r.summary
    w_final = math.sqrt(1.6 / (0.055 * 0.5**2))  # eq 5 with c = 1.6 N m, L = 0.5 m, m = 55 g: 10.787 rad/s
    assert s["simulation_only"]["omega0_true_final"] == pytest.approx(w_final, rel=1e-12)
    assert s["simulation_only"]["omega0_true_initial"] == pytest.approx(15.2, rel=2e-4)  # 27.7 g (METHOD-NOTES)
    last = [i for i in s["identifications"] if i["accepted"]][-1]
    assert s["omega0_final"] == last["omega0_estimate"] == r.columns["omega0_used"][-1]
    assert abs(s["omega0_final"] / w_final - 1.0) < 0.01  # within 1 %, the paper's figure
    assert "omega0_true" not in s and "t_within_1pct" not in s  # truth only under simulation_only


# ---- a synthetic record with closed forms ----
E, TAU = 0.1, 0.1  # rad, s: the error after the move's end is E exp(-(t - t_end)/TAU)
R = math.exp(-TS / TAU)


def _record(amplitude: float) -> tuple[dict[str, np.ndarray], TrajectoryParams]:
    """One 1 s move from t = 0, 2 s of samples; the tip follows the reference, then overshoots by E and decays."""
    traj = TrajectoryParams(amplitude=amplitude, move_time=1.0, moves=1)
    t = np.arange(1000) * TS
    ref = np.where(t < 1.0 - 1e-9, amplitude * t, amplitude)  # the shape during the move does not matter here
    j = np.round((t - 1.0) / TS)
    tip = ref + np.where(t >= 1.0 - 1e-9, math.copysign(E, amplitude) * R**j, 0.0)
    nan = np.full(t.size, np.nan)
    return {"t": t, "theta_t": tip, "theta_t_ref": ref, "theta_t_true": nan, "omega0_true": nan}, traj


@pytest.mark.parametrize("amplitude", [1.0, -1.0])
def test_move_figures_against_the_closed_form(amplitude: float) -> None:
    cols, traj = _record(amplitude)
    (move,) = moves_of(traj, t_last=float(cols["t"][-1]))
    assert (move.t_start, move.t_end, move.window_end) == (0.0, 1.0, 1.0 + SETTLE_WINDOW_S)
    fig = tip_figures(cols["t"], cols["theta_t"], cols["theta_t_ref"], move)
    n_after = 500  # samples 1.000 .. 1.998 s
    geometric = E * E * (1.0 - R ** (2 * n_after)) / (1.0 - R * R)  # sum of E^2 R^(2j), j < 500
    # closed form vs numpy's sum of the same 1000 terms: rounding only, ~1e-15 relative
    assert fig["rms_tip_error"] == pytest.approx(math.sqrt(geometric / 1000), rel=1e-12)
    assert fig["max_abs_tip_error"] == pytest.approx(E, rel=1e-15)
    assert fig["overshoot"] == pytest.approx(E / abs(amplitude), rel=1e-15)
    # first j with E R^j <= 2 % of the amplitude: ceil(ln(0.02/E) / ln R) = ceil(80.47) = 81 samples
    j_settle = math.ceil(math.log(SETTLE_BAND * abs(amplitude) / E) / math.log(R))
    assert j_settle == 81
    assert fig["settling_time"] == pytest.approx(j_settle * TS, abs=1e-12)
    # from an update at 1.5 s to the window's end: samples j = 250 .. 499
    late = tip_figures(cols["t"], cols["theta_t"], cols["theta_t_ref"], move, t_from=1.5)
    tail = E * E * (R ** (2 * 250) - R ** (2 * n_after)) / (1.0 - R * R)
    assert late["rms_tip_error"] == pytest.approx(math.sqrt(tail / 250), rel=1e-12)


def test_windows_are_cut_at_the_next_move_and_flagged_when_the_run_ends_first() -> None:
    traj = TrajectoryParams(amplitude=1.0, move_time=1.0, dwell_time=0.5, moves=3)
    moves = moves_of(traj, t_last=3.2)
    assert [(m.t_start, m.t_end, m.window_end) for m in moves] == [(0.0, 1.0, 1.5), (1.5, 2.5, 3.0), (3.0, 4.0, 5.0)]
    assert [m.target for m in moves] == [1.0, 0.0, 1.0]
    cols, _ = _record(1.0)
    d = move_dicts(cols, TrajectoryParams(amplitude=1.0, move_time=1.0, moves=1), sample_time=TS)
    assert d[0]["complete"] and "simulation_only" not in d[0]  # no truth (hardware): measured figures only
    cut = {k: v[:900] for k, v in cols.items()}  # ends at 1.798 s, before the window's 2 s
    (short,) = move_dicts(cut, TrajectoryParams(amplitude=1.0, move_time=1.0, moves=1), sample_time=TS)
    assert not short["complete"]

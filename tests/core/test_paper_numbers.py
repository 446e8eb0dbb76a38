"""The paper's experiments with the default noise (Sec. IV): identification by Delta, tracking, payload change.

Figures are judged against the simulation's truth columns (``omega0_true``,
``theta_t_true``), which the controller never sees.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import COLUMNS, RunResult, apply_overrides, scenario_config, simulate

SEEDS = range(20)  # the issue asks for at least 20 seeds per scenario
WITHIN = 0.01  # "within 1 %" (issue 2)


@pytest.fixture(scope="module")
def runs() -> dict[str, list[RunResult]]:
    names = ("paper-exp1", "paper-exp2", "fixed-omega0", "payload-change")
    return {name: [simulate(scenario_config(name), seed=s) for s in SEEDS] for name in names}


@pytest.mark.parametrize("name", ["paper-exp1", "paper-exp2"])
def test_identified_within_one_percent_by_delta(runs: dict[str, list[RunResult]], name: str) -> None:
    delta = scenario_config(name).estimator.delta
    for r in runs[name]:
        first = r.summary["identifications"][0]
        assert first["t_update"] is not None and first["t_update"] <= delta + 1e-9
        assert first["accepted"]
        true = first["simulation_only"]["omega0_true"]
        assert abs(first["omega0_estimate"] / true - 1.0) <= WITHIN, (r.summary["seed"], first)
        assert true == pytest.approx(15.2, rel=2e-4)  # 27.7 g gives 15.2 rad/s (METHOD-NOTES)


def _rms_tip_error(r: RunResult, t_from: float) -> float:
    c = r.columns
    sel = c["t"] >= t_from
    e = c["theta_t_true"][sel] - c["theta_t_ref"][sel]
    return float(np.sqrt(np.mean(e * e)))


def test_adaptive_tracks_better_than_fixed_omega0(runs: dict[str, list[RunResult]]) -> None:
    """Measure: RMS of true tip minus reference, same seed for both runs, from t_update (and 0.5 s later) to the end.

    At the update both arms carry the same lag (~0.1 rad: identical until then), which dominates
    an RMS from t_update; so from t_update we demand only "better" (measured ratio 0.70). METHOD-NOTES:
    with the update the error decays within about 0.5 s while the fixed arm oscillates and decays
    slowly; from t_update + 0.5 s we demand a ratio below 0.25 (measured 0.08: 1.5e-3 vs 1.8e-2 rad).
    """
    for adaptive, fixed in zip(runs["paper-exp1"], runs["fixed-omega0"], strict=True):
        t_update = adaptive.summary["t_update"]
        a, f = _rms_tip_error(adaptive, t_update), _rms_tip_error(fixed, t_update)
        assert a < f, (adaptive.summary["seed"], a, f)
        a, f = _rms_tip_error(adaptive, t_update + 0.5), _rms_tip_error(fixed, t_update + 0.5)
        assert a < 0.25 * f, (adaptive.summary["seed"], a, f)
        assert adaptive.summary["simulation_only"]["rms_tip_error_update_to_end"] == pytest.approx(
            _rms_tip_error(adaptive, t_update), rel=1e-12
        )


def test_payload_change_reidentified_within_half_a_second(runs: dict[str, list[RunResult]]) -> None:
    cfg = scenario_config("payload-change")
    change = cfg.payload.change_time
    assert change is not None
    for r in runs["payload-change"]:
        idents = r.summary["identifications"]
        assert len(idents) >= 2, r.summary["events"]
        second = idents[1]
        assert second["t_start"] >= change - 1e-9  # started by the change, not before
        assert second["t_update"] is not None and second["t_update"] - change <= 0.5, second
        # omega0_true of an identification is the truth at its start: after the change, 27.7 g -> 55 g.
        true = second["simulation_only"]["omega0_true"]
        assert true == pytest.approx(np.sqrt(1.6 / (0.055 * 0.25)), rel=1e-12)
        assert abs(second["omega0_estimate"] / true - 1.0) <= WITHIN, (r.summary["seed"], second)
        assert second["accepted"]
        used_after = r.columns["omega0_used"][r.columns["t"] > second["t_update"] + 1e-9]
        assert np.all(used_after == second["omega0_estimate"])  # the controller really runs with it


@pytest.mark.parametrize(
    ("scenario", "limit"),
    [("paper-exp1", None), ("paper-exp2", None), ("fixed-omega0", None), ("paper-exp1", 0.1), ("paper-exp1", 1.5)],
)
def test_voltage_never_exceeds_the_limit(scenario: str, limit: float | None) -> None:
    base = scenario_config(scenario)
    cfg = base if limit is None else apply_overrides(base, {"plant.voltage_limit": limit})
    lim = cfg.plant.voltage_limit
    for seed in range(5):
        r = simulate(cfg, seed=seed)
        u = r.columns["u"]
        assert np.all(np.abs(u) <= lim)  # exact: the clip returns the limit itself
        if limit is None and scenario in ("paper-exp1", "paper-exp2"):
            # The paper's Fig. 7 saturates before the update on its hardware; this model does not
            # (METHOD-NOTES): measured max |u| before 0.5 s 2.2-4.0 V (guess 9), 0.7-0.8 V (guess 20).
            # The presets swap the gains raw, as the paper does: with guess 9 theta_m_ref steps by ~0.014 rad
            # at the update and the inner loop's ~795 V/rad turn that into a ~11 V demand (METHOD-NOTES), the
            # one clipped sample of the run; with guess 20 the step is smaller and nothing clips. (With the
            # product's bumpless retune no sample of these runs saturates: tests/core/test_bumpless.py.)
            t = r.columns["t"]
            before = t < r.summary["t_update"]
            assert np.max(np.abs(u[before])) < 0.5 * lim
            clipped = t[np.abs(u) == lim]
            expected = [r.summary["t_update"]] if scenario == "paper-exp1" else []
            assert clipped.tolist() == pytest.approx(expected, abs=1e-12), clipped
        if limit == 0.1:
            assert r.summary["saturated_fraction"] > 0.5  # the tiny limit is really binding


def test_same_seed_same_run_bit_for_bit() -> None:
    cfg = scenario_config("payload-change")
    a, b = simulate(cfg, seed=123), simulate(cfg, seed=123)
    assert list(a.columns) == list(COLUMNS)
    for name in COLUMNS:
        assert np.array_equal(a.columns[name], b.columns[name], equal_nan=True), name
    assert a.summary == b.summary or _same_json(a.summary, b.summary)
    c = simulate(cfg, seed=124)
    assert not np.array_equal(a.columns["gamma_coup"], c.columns["gamma_coup"])
    assert not np.array_equal(a.columns["theta_t_true"], c.columns["theta_t_true"])


def _same_json(x: object, y: object) -> bool:
    """Equality that treats NaN as equal to NaN (summaries may carry NaN-free floats only, but be safe)."""
    if isinstance(x, float) and isinstance(y, float):
        return x == y or (np.isnan(x) and np.isnan(y))
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(_same_json(x[k], y[k]) for k in x)
    if isinstance(x, list) and isinstance(y, list):
        return len(x) == len(y) and all(_same_json(p, q) for p, q in zip(x, y, strict=True))
    return x == y

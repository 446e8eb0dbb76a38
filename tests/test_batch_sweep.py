"""Sweeps run the single run's method: re-identification and the detector stay on, payload changes run."""

from __future__ import annotations

from flexarm_core import Config, apply_overrides, simulate
from flexarm_core.batch.sweep import grid_points, run_sweep, sweep_config
from tests.unheld import payload_unheld


def test_sweep_keeps_automatic_reidentification_and_the_detector() -> None:
    point = grid_points([15.2], [9.0], [5.0], ["algebraic"], [1])[0]
    cfg = sweep_config(Config(), point)
    assert cfg.estimator.auto_reidentify  # today's main forced it off
    assert cfg.divergence.enabled  # and the loss-of-control detector
    off = sweep_config(apply_overrides(Config(), {"estimator.auto_reidentify": False,
                                                  "divergence.enabled": False}), point)  # fmt: skip
    assert not off.estimator.auto_reidentify and not off.divergence.enabled  # the base's choice is kept


def test_payload_change_sweep_rows_are_single_runs() -> None:
    """A sweep over the payload-change scenario at 1x and 5x noise: each row's final omega0, its
    identifications and re-identifications are those of ``simulate(sweep_config(...))``."""
    base = payload_unheld({"run.duration": 3.5})
    points = grid_points([15.2, 25.0], [9.0], [1.0, 5.0], ["algebraic"], [3])
    result = run_sweep(points, base=base, workers=1)
    for point, row, idents in zip(result.points, result.rows(), result.batch.identifications, strict=True):
        s = simulate(sweep_config(base, point), seed=point.seed).summary
        assert row["omega0_final"] == s["omega0_final"]  # bit-identical (tests/test_batch_parity.py)
        assert row["omega0_true_final"] == s["simulation_only"]["omega0_true_final"]
        assert row["identifications"] == len(s["identifications"]) == len(idents)
        assert [d["omega0_estimate"] for d in idents] == [d["omega0_estimate"] for d in s["identifications"]]
        assert row["reidentifications"] >= 1  # the payload change at 2.2 s was caught
        assert row["loss_episodes"] == (0 if s["loss_of_control"] is None else s["loss_of_control"]["episodes"])


def test_light_arm_sweep_rows_report_loss_of_control() -> None:
    """Issue 9 finding 5 in a sweep (true omega0 80 rad/s, guess 9): the row says control was lost, as
    the single run's summary does."""
    # the nominal reference: the defaults' provisional retunes from 0.12 s retune this arm before it is lost
    base = apply_overrides(Config(), {"run.duration": 1.2, "controller.replan": False,
                                      "controller.provisional_start": 0.0})  # fmt: skip
    point = grid_points([80.0], [9.0], [1.0], ["algebraic"], [0])[0]
    row = run_sweep([point], base=base, workers=1).rows()[0]
    s = simulate(sweep_config(base, point), seed=0).summary
    assert s["loss_of_control"] is not None
    assert row["loss_episodes"] == s["loss_of_control"]["episodes"] >= 1
    assert row["omega0_final"] == s["omega0_final"]

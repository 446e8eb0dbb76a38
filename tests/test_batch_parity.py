"""The batch engine is the single run's method: residual monitor, re-identification and payload change.

Each member of a batch is checked against :func:`flexarm_core.simulate` with the same config and
seed: every recorded signal bit for bit, every identification and every event (payload change,
residual mismatch with its ratio and significance, identification start, omega0 update, failure
and its reason) equal, and the per-run figures equal to the summary's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from flexarm_core import COLUMNS, Config, apply_overrides, scenario_config, simulate
from flexarm_core.batch import BatchResult, run_batch
from flexarm_core.run.controller import Identification
from tests.unheld import payload_unheld

PAYLOAD = payload_unheld({"divergence.enabled": False})
IDENT_KEYS = tuple(Identification(0.0, "start").as_dict())

# (tip mass [kg], new tip mass [kg], method, torque noise std [N m], adapt, seed): the nominal arm at the
# default noise, a light and a heavy arm, 5x noise (the monitor misfires there: issue 9 finding 2), a
# lighter new payload, svf-ls, adaptation off (no automatic re-identification then), and the softest arm.
MEMBERS = [
    (0.0277, 0.055, "algebraic", 1e-5, True, 1),
    (0.005, 0.055, "algebraic", 5e-5, True, 2),
    (0.2, 0.4, "algebraic", 1e-5, True, 3),
    (0.0277, 0.055, "algebraic", 5e-5, True, 4),
    (0.06, 0.02, "svf-ls", 1e-5, True, 5),
    (0.0277, 0.055, "svf-ls", 5e-5, True, 6),
    (0.0277, 0.055, "algebraic", 1e-5, False, 7),
    # the softest arm at 2x noise: each retune lowers the outer pole for the voltage (tuning.py), per member
    (1.0, 0.5, "algebraic", 2e-5, True, 8),
]


def _configs(base: Config, members: list[tuple[Any, ...]]) -> tuple[list[Config], list[int]]:
    configs = []
    for m, m_new, method, std, adapt, _ in members:
        overrides = {"plant.tip_mass": m, "payload.new_tip_mass": m_new, "estimator.method": method,
                     "sensors.torque_noise_std": std, "controller.adapt": adapt}  # fmt: skip
        configs.append(apply_overrides(base, overrides))
    return configs, [seed for *_, seed in members]


def _assert_member_is_single_run(batch: BatchResult, i: int, config: Config, seed: int) -> dict[str, Any]:
    single = simulate(config, seed=seed)
    for name in COLUMNS:
        # Bit-identical: the same IEEE operations in the same order (numpy elementwise ops neither fuse
        # nor reorder), the same noise stream, the same sample at which every restart and retune happens.
        np.testing.assert_array_equal(batch.columns[name][i], single.columns[name], err_msg=f"run {i}: {name}")
    s = single.summary
    assert batch.identifications[i] == [{k: d[k] for k in IDENT_KEYS} for d in s["identifications"]], f"run {i}"
    assert batch.events[i] == single.events, f"run {i}"
    row = batch.rows()[i]
    sim = s["simulation_only"]
    assert row["omega0_final"] == s["omega0_final"]
    assert row["omega0_true_final"] == sim["omega0_true_final"]
    assert row["final_rel_error"] == (s["omega0_final"] - sim["omega0_true_final"]) / sim["omega0_true_final"]
    assert row["omega0_estimate"] == s["omega0_estimate"]
    assert row["t_update"] == s["t_update"]
    assert row["t_within_1pct"] == sim["t_within_1pct"]
    assert row["accepted"] == s["identifications"][0]["accepted"]
    assert row["identifications"] == len(s["identifications"])
    assert row["reidentifications"] == sum(d["reason"] == "residual" for d in s["identifications"])
    assert row["accepted_identifications"] == sum(d["accepted"] for d in s["identifications"])
    assert row["failed_identifications"] == sum(d["failure"] is not None for d in s["identifications"])
    assert row["max_abs_voltage"] == s["max_abs_voltage"]
    # The batch sums squares sample by sample, summary uses np.mean (pairwise summation): over n = 3000
    # samples the two roundings differ by at most ~n eps = 3000 * 1.1e-16 = 3.3e-13 relative; 1e-12 is that
    # with margin. The signals themselves are bit-identical (above), so nothing else can differ.
    assert row["rms_tip_error"] == pytest.approx(sim["rms_tip_error"], rel=1e-12, abs=0.0)
    after = sim["rms_tip_error_update_to_end"]
    assert (row["rms_tip_error_after_update"] is None) == (after is None)
    if after is not None:
        assert row["rms_tip_error_after_update"] == pytest.approx(after, rel=1e-12, abs=0.0)
        assert row["max_abs_tip_error_after_update"] == sim["max_abs_tip_error_update_to_end"]
    assert row["saturated_fraction"] == pytest.approx(s["saturated_fraction"], rel=1e-15)  # a count over n
    return s


def test_payload_change_with_auto_reidentify_equals_single_runs() -> None:
    configs, seeds = _configs(PAYLOAD, MEMBERS)
    batch = run_batch(configs, seeds, record=True)
    for i, (config, seed) in enumerate(zip(configs, seeds, strict=True)):
        _assert_member_is_single_run(batch, i, config, seed)
    r = batch.runs
    # The paths were exercised: every adapting member re-identified after the change and ended on an
    # accepted omega0; at 5x noise the monitor fired more than once (spurious re-identifications,
    # finding 2); the member without adaptation never re-identified. (3 before svf-ls kept its filters
    # running across restarts: its failed re-identifications after the change had re-fired the monitor.)
    adapt = r["adapt"]
    # re-identified after the change at 2.2 s: by the monitor (reason residual) or, where the monitor's window
    # was still open or had failed when a move started, by that move (reason move)
    after = [any(d["reason"] in ("residual", "move") and d["t_start"] >= 2.2 for d in m) for m in batch.identifications]
    assert all(a for a, on in zip(after, adapt, strict=True) if on), batch.identifications
    assert max(sum(d["reason"] != "start" for d in m) for m in batch.identifications) >= 2  # residual or move
    assert (r["reidentifications"][~adapt] == 0).all()
    assert (r["failed_identifications"] > 0).any()  # a refusal's reason is compared too
    assert {e["type"] for ev in batch.events for e in ev} >= {
        "payload_change",
        "residual_mismatch",
        "identification_start",
        "omega0_update",
        "identification_failed",
    }


def test_reidentification_with_ramp_retune_and_freeze_at_delta() -> None:
    """A re-identification that ends at Delta (no early update), retuned by a gain ramp, and one cut
    short by the end of the run (finding 6), judged alike by the batch."""
    base = apply_overrides(PAYLOAD, {"estimator.early_update": False, "controller.retune": "ramp",
                                     "run.duration": 2.6})  # fmt: skip
    members = [(0.0277, 0.055, "algebraic", 1e-5, True, 11), (0.0277, 0.055, "svf-ls", 1e-5, True, 12),
               (0.1, 0.3, "algebraic", 2e-5, True, 13)]  # fmt: skip
    configs, seeds = _configs(base, members)
    batch = run_batch(configs, seeds, record=True)
    for i, (config, seed) in enumerate(zip(configs, seeds, strict=True)):
        _assert_member_is_single_run(batch, i, config, seed)
    verdicts = {d["verdict"] for member in batch.identifications for d in member}
    assert "run_ended" in verdicts  # the change at 2.2 s leaves less than Delta = 0.5 s


def test_paper_experiment_with_auto_reidentify_on_equals_single_runs() -> None:
    """paper-exp1 as sweeps now run it (the monitor on, no payload change), noise 1x to 5x."""
    base = apply_overrides(scenario_config("paper-exp1"), {"divergence.enabled": False})
    members = [(0.0277, 0.055, "algebraic", std, True, seed) for seed, std in ((0, 1e-5), (1, 5e-5), (2, 5e-5))]
    configs, seeds = _configs(base, members)
    batch = run_batch(configs, seeds, record=True)
    for i, (config, seed) in enumerate(zip(configs, seeds, strict=True)):
        _assert_member_is_single_run(batch, i, config, seed)


@pytest.mark.parametrize("response", ["auto", "stop", "conservative"])
def test_loss_of_control_equals_single_runs(response: str) -> None:
    """Issue 9 finding 5's arm (1 g, guess 9 rad/s: unstable until the update) with each response, and
    arms that keep control: the detector's events, its response (a retune to the last good omega0,
    outer feedback off, 0 V) and the summary's ``loss_of_control`` are the single run's."""
    base = apply_overrides(scenario_config("paper-exp1"), {"divergence.enabled": True,
                                                           "divergence.response": response})  # fmt: skip
    members = [(0.001, 0.055, "algebraic", 1e-5, True, 1), (0.002, 0.055, "algebraic", 1e-5, True, 2),
               (0.001, 0.055, "svf-ls", 5e-5, True, 3), (0.0277, 0.055, "algebraic", 1e-5, True, 4)]  # fmt: skip
    configs, seeds = _configs(base, members)
    batch = run_batch(configs, seeds, record=True)
    for i, (config, seed) in enumerate(zip(configs, seeds, strict=True)):
        s = _assert_member_is_single_run(batch, i, config, seed)
        assert batch.loss_of_control[i] == s["loss_of_control"], f"run {i}"
        row = batch.rows()[i]
        loss = s["loss_of_control"]
        assert row["loss_episodes"] == (0 if loss is None else loss["episodes"])
        assert row["lost_at_end"] == (loss is not None and loss["lost_at_end"])
    lost = [loss for loss in batch.loss_of_control if loss is not None]
    assert len(lost) >= 2 and batch.loss_of_control[3] is None  # the light arms lose control, the nominal not
    assert all(loss["response"].startswith("last_good" if response == "auto" else response) for loss in lost)
    if response != "stop":
        assert any(e["type"] == "control_recovered" for ev in batch.events for e in ev)


def test_batch_refuses_members_with_different_payload_times() -> None:
    with pytest.raises(ValueError, match=r"payload\.change_time"):
        run_batch([PAYLOAD, apply_overrides(PAYLOAD, {"payload.change_time": 3.0})], [0, 1])


def test_a_heavy_payloads_kept_omega0_equals_single_runs() -> None:
    """A 0.8 kg tip saturates under the identified omega0: the single run keeps that omega0 on loss of
    control (tests/core/test_divergence.py); the batch's response is the same, event for event."""
    # the outer pole kept at 10 rad/s whatever the noise voltage, as in test_divergence.py: lowered (the
    # default, tuning.py), this arm no longer saturates into a loss of control
    base = apply_overrides(PAYLOAD, {"payload.change_time": None, "run.duration": 3.0,
                                     "controller.max_noise_voltage": 0.0, "divergence.enabled": True})  # fmt: skip
    members = [(0.8, 0.055, "algebraic", 1e-5, True, seed) for seed in (0, 1)]
    configs, seeds = _configs(base, members)
    batch = run_batch(configs, seeds, record=True)
    for i, (config, seed) in enumerate(zip(configs, seeds, strict=True)):
        s = _assert_member_is_single_run(batch, i, config, seed)
        assert batch.loss_of_control[i] == s["loss_of_control"], f"run {i}"
    kept = [loss for loss in batch.loss_of_control if loss is not None and "kept" in loss["response"]]
    assert kept, batch.loss_of_control  # the branch under test was taken


def test_the_payload_change_scenario_equals_single_runs() -> None:
    """The payload-change scenario as it is (re-plan, provisional retunes, a move that starts unidentified
    restarting the identification, the loss-of-control detector on): each member's identifications restart
    at its own samples and the batch runs it bit for bit as the single run."""
    base = scenario_config("payload-change")
    members = [(0.0277, 0.0132, "algebraic", 1e-5, True, 21),  # 15.2 -> 22 rad/s
               (0.0277, 0.1, "algebraic", 1e-5, True, 2),  # -> 8 rad/s
               (0.00123, 0.00246, "svf-ls", 2e-5, True, 6),  # 72 rad/s: imprecise windows, moves restart them
               (0.0277, 0.055, "algebraic", 1e-5, False, 24),  # no adaptation: no restart of its own
               (0.0019, 0.0038, "algebraic", 2e-5, True, 18),  # 58 rad/s
               (0.5, 0.25, "algebraic", 1e-5, True, 26)]
    configs, seeds = _configs(base, members)
    batch = run_batch(configs, seeds, record=True)
    for i, (config, seed) in enumerate(zip(configs, seeds, strict=True)):
        _assert_member_is_single_run(batch, i, config, seed)
    assert any(any(e["type"] == "omega0_provisional" for e in ev) for ev in batch.events)
    starts = [{d["reason"] for d in member} for member in batch.identifications]
    assert any("move" in s for s in starts), starts  # the branch under test was taken
    assert starts[3] == {"start"}  # adaptation off: nothing restarts

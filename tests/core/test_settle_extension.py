"""``estimator.settle_extension``: an identification whose estimate has not settled at Delta may
go on for that long and ends, accepted, at the first sample where it passes; 0 keeps the paper's
freeze at Delta. Single runs and the batch engine alike."""

from __future__ import annotations

import pytest

from flexarm_core import apply_overrides, simulate
from flexarm_core.batch import run_batch
from tests.mechanisms_on import with_mechanisms
from tests.test_batch_parity import _assert_member_is_single_run
from tests.unheld import payload_unheld

# Delta = 0.12 s: the estimate is reported from min_time = 0.1 s and needs settle_window = 0.05 s
# of steady values, so at Delta it cannot have settled (the freeze fails, whatever the noise)
SHORT = apply_overrides(with_mechanisms("paper-exp1"), {"estimator.delta": 0.12, "run.duration": 1.0})


def test_without_extension_the_freeze_at_delta_fails_unsettled() -> None:
    result = simulate(SHORT, seed=0)
    first = result.summary["identifications"][0]
    assert not first["accepted"] and first["verdict"] == "not_settled"
    failed = [e for e in result.events if e["type"] == "identification_failed"]
    assert failed[0]["t"] == pytest.approx(0.12)  # at Delta, not later


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_extension_accepts_at_the_first_settled_sample_after_delta(seed: int) -> None:
    config = apply_overrides(SHORT, {"estimator.settle_extension": 0.5})
    result = simulate(config, seed=seed)
    first = result.summary["identifications"][0]
    assert first["accepted"] and first["verdict"] == "accept"
    # settled needs min_time + settle_window = 0.15 s at the least; accepted inside the extension
    assert 0.15 - 1e-9 <= first["t_update"] < 0.12 + 0.5
    # paper-exp1's arm is 15.2 rad/s; within 1 % at ~0.15 s (docs/results.md: within 1 % from 0.13 s)
    assert first["omega0_estimate"] == pytest.approx(15.2, rel=0.01)
    used = result.columns["omega0_used"]
    t = result.columns["t"]
    assert (used[t < first["t_update"] - 1e-9] == 9.0).all()  # the controller kept the guess until then


def test_the_batch_engine_extends_alike() -> None:
    payload = payload_unheld({
        "estimator.early_update": False, "estimator.settle_extension": 0.5, "divergence.enabled": False,
        "run.duration": 4.0})  # fmt: skip
    configs = [apply_overrides(SHORT, {"estimator.settle_extension": 0.5, "divergence.enabled": False,
                                       "estimator.auto_reidentify": True}),
               payload, apply_overrides(payload, {"sensors.torque_noise_std": 2e-5})]  # fmt: skip
    # the batch engine needs one sample time, duration and payload schedule per batch: two batches
    for group, seeds in (([configs[0]], [5]), (configs[1:], [6, 7])):
        batch = run_batch(group, seeds, record=True)
        for i, (config, seed) in enumerate(zip(group, seeds, strict=True)):
            _assert_member_is_single_run(batch, i, config, seed)

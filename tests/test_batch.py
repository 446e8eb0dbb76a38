"""The vectorised engine against single runs: same config and seed, same signals."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import COLUMNS, Config, apply_overrides, scenario_config, simulate, tip_mass_from_omega0
from flexarm_core.batch import run_batch

BASE = apply_overrides(scenario_config("paper-exp1"), {"estimator.auto_reidentify": False,
                                                       "divergence.enabled": False})

# (omega0 true, initial guess, noise std, encoder step, method, adapt): both methods, both guesses of
# the paper, no noise / default / 5x, the range ends, a fixed-omega0 member.
MEMBERS = [
    (15.2, 9.0, 1e-5, 7e-5, "algebraic", True),
    (8.0, 20.0, 1e-5, 7e-5, "algebraic", True),
    (30.0, 9.0, 5e-5, 7e-5, "svf-ls", True),
    (12.0, 9.0, 0.0, 0.0, "svf-ls", True),
    (15.2, 9.0, 1e-5, 7e-5, "algebraic", False),
    (25.0, 15.0, 2e-5, 7e-5, "svf-ls", False),
    (15.2, 9.0, 1e-5, 7e-5, "algebraic", True),  # same plant as member 0, other seed: shared tables
]


def _configs(base: Config) -> list[Config]:
    return [
        apply_overrides(
            base,
            {
                "plant.tip_mass": tip_mass_from_omega0(w),
                "controller.omega0_initial": w0,
                "sensors.torque_noise_std": std,
                "sensors.encoder_resolution": q,
                "estimator.method": m,
                "controller.adapt": adapt,
            },
        )
        for w, w0, std, q, m, adapt in MEMBERS
    ]


def _assert_same_as_single(configs: list[Config], seeds: list[int]) -> None:
    batch = run_batch(configs, seeds, record=True)
    rows = batch.rows()
    for i, (config, seed) in enumerate(zip(configs, seeds, strict=True)):
        single = simulate(config, seed=seed)
        for name in COLUMNS:
            # Bit-identical: the batch performs the same IEEE operations in the same order as the scalar
            # code (numpy elementwise ops do not fuse or reorder), with the same noise stream.
            np.testing.assert_array_equal(batch.columns[name][i], single.columns[name], err_msg=f"run {i}: {name}")
        s, row = single.summary, rows[i]
        assert row["omega0_estimate"] == s["omega0_estimate"]
        assert row["t_update"] == s["t_update"]
        assert row["t_within_1pct"] == s["simulation_only"]["t_within_1pct"]
        assert row["accepted"] == s["identifications"][0]["accepted"]
        # Every identification has ended by the summary: frozen (an estimate) or failed (the run's end too).
        assert row["status"] == ("frozen" if s["identifications"][0]["omega0_estimate"] is not None else "failed")
        for key in ("rms_tip_error_after_update", "max_abs_tip_error_after_update"):
            mine = s["simulation_only"][key.replace("after_update", "update_to_end")]
            if mine is None:
                assert row[key] is None
            else:
                # The batch sums squares sample by sample; summary uses np.mean (pairwise summation):
                # rounding differs by at most ~n eps = 1000 * 1.1e-16 relative. 1e-12 is that with margin.
                assert row[key] == pytest.approx(mine, rel=1e-12, abs=0.0)
        assert row["max_abs_voltage"] == s["max_abs_voltage"]
        assert row["saturated_fraction"] == pytest.approx(s["saturated_fraction"], rel=1e-15)


def test_batch_equals_single_runs() -> None:
    configs = _configs(BASE)
    _assert_same_as_single(configs, list(range(11, 11 + len(configs))))


def test_batch_equals_single_runs_with_early_update_and_no_friction() -> None:
    base = apply_overrides(BASE, {"estimator.early_update": True, "plant.coulomb_torque": 0.0})
    configs = _configs(base)[:3]
    _assert_same_as_single(configs, [5, 6, 7])


def test_batch_equals_single_runs_off_nominal_and_cut_short() -> None:
    """The supervisor's refusals (the ends of the tip-mass range: not settled, no fit) and a run that ends
    at 0.3 s, before Delta (finding 6: failed, "the run ended ..."), judged alike by the batch."""
    members = [
        (2.6, 9.0, 1e-5, 7e-5, "algebraic", True),
        (2.6, 9.0, 1e-5, 7e-5, "svf-ls", True),
        (78.0, 9.0, 5e-5, 7e-5, "algebraic", True),
        (78.0, 9.0, 5e-5, 7e-5, "svf-ls", False),
    ]
    configs = [
        apply_overrides(
            BASE,
            {
                "plant.tip_mass": tip_mass_from_omega0(w),
                "controller.omega0_initial": w0,
                "sensors.torque_noise_std": std,
                "sensors.encoder_resolution": q,
                "estimator.method": m,
                "controller.adapt": adapt,
                "estimator.acceptance": True,  # the paper's preset takes every quotient: no "failed" to compare
            },
        )
        for w, w0, std, q, m, adapt in members
    ]
    statuses = {row["status"] for row in run_batch(configs, [0, 1, 2, 3]).rows()}
    assert statuses == {"frozen", "failed"}  # both outcomes are exercised
    _assert_same_as_single(configs, [0, 1, 2, 3])
    short = [apply_overrides(c, {"run.duration": 0.3}) for c in configs[:2]]
    assert {row["status"] for row in run_batch(short, [5, 6]).rows()} == {"failed"}
    _assert_same_as_single(short, [5, 6])


def test_noise_stream_across_sensor_blocks() -> None:
    # 4.5 s at 2 ms is 2250 samples; Ts = 1 ms makes it 4500 > 4096: the second block of Sensors' draws.
    base = apply_overrides(BASE, {"run.duration": 4.5, "run.sample_time": 1e-3, "controller.inner_pole": 95.0})
    _assert_same_as_single(_configs(base)[:2], [3, 4])


def test_batch_rejects_what_it_does_not_model() -> None:
    # The residual monitor, the payload change and the loss-of-control detector are modelled
    # (tests/test_batch_parity.py); what must be shared still is checked.
    with pytest.raises(ValueError, match=r"payload\.change_time"):
        run_batch([BASE, apply_overrides(BASE, {"payload.change_time": 1.0})], [0, 1])
    with pytest.raises(ValueError, match=r"trajectory\.amplitude"):
        run_batch([BASE, apply_overrides(BASE, {"trajectory.amplitude": 0.5})], [0, 1])

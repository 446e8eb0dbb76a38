"""The known-omega0 shadow ratio of a run's moves."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import Config, apply_overrides, scenario_config, simulate


def test_known_shadow_ratio_is_one_for_the_known_loop_and_matches_a_separate_known_run() -> None:
    w = Config().plant.omega0
    known = simulate(apply_overrides(Config(), {"controller.omega0_initial": w, "controller.adapt": False}), seed=4)
    k = known.summary["simulation_only"]["known_omega0"]
    assert k["first_move_ratio_to_known"] == 1.0  # the same loop, the same noise: the same bits
    adaptive = simulate(scenario_config("paper-exp1"), seed=4)
    mv = adaptive.summary["moves"][0]["simulation_only"]
    # the shadow's figure is the separate known run's move figure (same config, seed and window)
    assert mv["known_true_rms_tip_error"] == pytest.approx(
        known.summary["moves"][0]["simulation_only"]["true_rms_tip_error"], rel=1e-12
    )
    assert mv["ratio_to_known"] == pytest.approx(mv["true_rms_tip_error"] / mv["known_true_rms_tip_error"], rel=1e-12)
    assert adaptive.summary["simulation_only"]["known_omega0"]["first_move_ratio_to_known"] > 1.0


def test_known_shadow_follows_the_true_omega0_at_the_sample_it_changes() -> None:
    from flexarm_core.run.known_shadow import (
        shadow_columns,  # here: the other tests fail one by one on a tree without it
    )

    cfg = scenario_config("payload-change")
    r = simulate(cfg, seed=0)
    w = r.columns["omega0_true"]
    shadow = shadow_columns(cfg, 0, w, until=cfg.run.duration)
    np.testing.assert_array_equal(shadow["omega0_true"], w)  # the shadow's plant changed when the run's did
    k = int(np.flatnonzero(w != w[0])[0])
    assert shadow["omega0_used"][k - 1] == w[0] and shadow["omega0_used"][k] == w[k]  # and its controller with it
    assert r.summary["simulation_only"]["known_omega0"]["payload_move_ratio_to_known"] is not None


def test_known_shadow_off() -> None:
    s = simulate(apply_overrides(Config(), {"run.known_shadow_max": 0.0}), seed=0).summary
    assert s["simulation_only"]["known_omega0"] is None
    assert "ratio_to_known" not in s["moves"][0]["simulation_only"]


def test_known_shadow_says_why_when_the_true_omega0_is_no_valid_controller_setting() -> None:
    # c = 20 N m, m = 1 g: omega0 = 283 rad/s, a feasible arm whose truth is above controller.omega0_initial's
    # 200 rad/s; the run's summary must still come out (it raised ParamError from the shadow's config)
    cfg = apply_overrides(Config(), {"plant.stiffness": 20.0, "plant.tip_mass": 1e-3,
                                     "controller.omega0_initial": 150.0, "run.duration": 1.2})  # fmt: skip
    k = simulate(cfg, seed=0).summary["simulation_only"]["known_omega0"]
    assert k["first_move_ratio_to_known"] is None
    assert "controller.omega0_initial" in k["unavailable"] and "200" in k["unavailable"]

"""Issue 13's mechanisms: the identification probe before the first move, and the known-omega0 shadow ratio."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import COLUMNS, Config, ParamError, apply_overrides, scenario_config, simulate, tip_mass_from_omega0
from flexarm_core.batch import run_batch
from flexarm_core.config.scenarios import PAPER_SCHEDULE
from flexarm_core.control.trajectory import RestToRest

PROBE = {"trajectory.probe_amplitude": 0.02, "trajectory.probe_time": 0.5, "trajectory.probe_rest": 1.0}
QUIET = {"divergence.enabled": False, "estimator.auto_reidentify": False}


def _poly(tau: float) -> float:
    """The degree-9 rest-to-rest polynomial of METHOD-NOTES, written out here (not the module's)."""
    return 126 * tau**5 - 420 * tau**6 + 540 * tau**7 - 315 * tau**8 + 70 * tau**9


def test_probe_is_an_out_and_back_rest_to_rest_then_the_moves_start_after_its_rest() -> None:
    with_probe = apply_overrides(Config(), {**PROBE, "trajectory.start_time": 0.2}).trajectory
    plain = apply_overrides(Config(), {"trajectory.start_time": 0.2}).trajectory
    ref, base = RestToRest(with_probe), RestToRest(plain)
    a, half = 0.02, 0.25
    for x in (0.03, 0.11, 0.2):  # out, then back: a P(x/half), then a (1 - P(x/half))
        # 1e-15 rad: the two forms of P differ only by rounding (values <= 0.02 rad)
        assert ref.evaluate(0.2 + x)[0] == pytest.approx(a * _poly(x / half), abs=1e-15)
        assert ref.evaluate(0.2 + half + x)[0] == pytest.approx(a * (1.0 - _poly(x / half)), abs=1e-15)
    # at the turn and at the end of the probe: at rest (derivatives 1-4 vanish at both ends of P)
    assert ref.evaluate(0.2 + half) == pytest.approx((a, 0.0, 0.0, 0.0, 0.0), abs=1e-12)
    for t in (0.2 + 0.5, 0.2 + 1.0, 0.2 + 1.5):  # the probe's end and its rest: all zero
        assert ref.evaluate(t) == (0.0, 0.0, 0.0, 0.0, 0.0)
    # the moves are the plain reference shifted by probe_time + probe_rest
    for x in (0.1, 0.5, 0.9, 1.2):
        # 1e-9: 1.7 + x and 0.2 + x round differently (~2e-16 s), times derivatives up to ~1e4 in these units
        assert ref.evaluate(1.7 + x) == pytest.approx(base.evaluate(0.2 + x), rel=1e-9, abs=1e-9)
    assert ref.end_time == pytest.approx(base.end_time + 1.5, abs=1e-12)


def test_without_probe_the_reference_is_unchanged_bit_for_bit() -> None:
    ref = RestToRest(Config().trajectory)
    p = Config().trajectory
    for t in np.linspace(0.0, 1.2, 37):
        tau = float(t) / p.move_time
        expect = _poly(tau) * p.amplitude if tau < 1.0 else p.amplitude
        assert ref.evaluate(float(t))[0] == pytest.approx(expect, abs=1e-12)


def test_probe_keys_are_validated_with_their_range() -> None:
    with pytest.raises(ParamError, match=r"trajectory.probe_amplitude.*\[0, 0.5\] rad"):
        apply_overrides(Config(), {"trajectory.probe_amplitude": 0.8})
    with pytest.raises(ParamError, match=r"trajectory.probe_time.*\[0.05, 10\] s"):
        apply_overrides(Config(), {"trajectory.probe_time": 0.0})


def test_the_probe_identifies_omega0_before_the_first_move_which_runs_tuned_to_it() -> None:
    w = 22.0
    cfg = apply_overrides(scenario_config("paper-exp1"), {
        **PROBE, **QUIET, "estimator.early_update": True, "run.duration": 3.0,
        "plant.tip_mass": tip_mass_from_omega0(w), "run.known_shadow_max": 0.0,
    })  # fmt: skip
    r = simulate(cfg, seed=2)
    s, c = r.summary, r.columns
    first = s["identifications"][0]
    assert first["accepted"] and first["t_update"] < 0.5 + 1.0  # before the first move starts
    mv = s["moves"][0]
    assert mv["t_start"] == pytest.approx(1.5)  # moves_of knows the probe
    at_start = int(np.searchsorted(c["t"], mv["t_start"] - 1e-9))
    # 1 %: the accuracy issue 9 asks of an accepted estimate
    assert abs(c["omega0_used"][at_start] / w - 1.0) < 0.01
    assert not np.any(np.abs(c["u"]) >= cfg.plant.voltage_limit)  # the probe's retune does not saturate


def test_probe_runs_in_the_batch_engine_bit_for_bit() -> None:
    """The batch engine shares RestToRest, so the probe needs no refusal there: same signals as single runs."""
    base = apply_overrides(scenario_config("paper-exp1"), {**QUIET, **PROBE, "run.duration": 2.0})
    configs = [apply_overrides(base, {"plant.tip_mass": tip_mass_from_omega0(w)}) for w in (12.0, 25.0)]
    batch = run_batch(configs, [0, 1], record=True)
    for i, cfg in enumerate(configs):
        single = simulate(cfg, seed=i)
        for name in COLUMNS:
            np.testing.assert_array_equal(batch.columns[name][i], single.columns[name], err_msg=name)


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
    # the paper's schedule, the move at t = 0, so that a 1.2 s run holds it (the defaults hold it until 1.5 s)
    cfg = apply_overrides(Config(), {**PAPER_SCHEDULE, "plant.stiffness": 20.0, "plant.tip_mass": 1e-3,
                                     "controller.omega0_initial": 150.0, "run.duration": 1.2})  # fmt: skip
    k = simulate(cfg, seed=0).summary["simulation_only"]["known_omega0"]
    assert k["first_move_ratio_to_known"] is None
    assert "controller.omega0_initial" in k["unavailable"] and "200" in k["unavailable"]

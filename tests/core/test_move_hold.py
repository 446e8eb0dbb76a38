"""A move due while omega0 is not identified is held for a probe (trajectory.hold_probe, issue 13).

The reference, the controller's gate, the run summary's move windows and the known-omega0 shadow are
each checked against something independent of the code under test (the batch engine's holds against
single runs: tests/test_batch_parity.py):
the unheld reference shifted in time, the degree-9 polynomial's closed form, and the run's own
recorded reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import Config, RunSession, apply_overrides, omega0_from_tip_mass, scenario_config
from flexarm_core.config.params import tip_mass_from_omega0
from flexarm_core.control.trajectory import RestToRest
from flexarm_core.run.known_shadow import result_with_shadow, shadow_columns

HOLD = {"trajectory.hold_probe": 0.05}


def _run(cfg: Config, seed: int = 1, *, at: dict[float, object] | None = None) -> RunSession:
    s = RunSession(cfg, seed=seed)
    while not s.done:
        for t_at, action in (at or {}).items():
            if abs(s.t - t_at) < 1e-9:
                action(s)  # type: ignore[operator]
        s.step()
    return s


def _events(s: RunSession, kind: str) -> list[dict[str, object]]:
    return [e for e in s.controller.events if e["type"] == kind]


def test_a_held_move_is_the_unheld_move_later_and_the_probe_is_the_polynomial_out_and_back() -> None:
    cfg = apply_overrides(Config(), {"trajectory.moves": 2, **HOLD})
    tr = cfg.trajectory
    plain, held = RestToRest(tr), RestToRest(tr)
    t1 = plain.move_start(1)  # 1.5 s: move 1 goes back from the amplitude to 0
    assert held.due(t1) == 0  # move 0 is still due: nothing passed it (go) or held it
    held.go()
    assert held.due(t1 - 0.01) is None and held.due(t1) == 1
    h = held.hold(t1, 0.05)
    length = tr.probe_time + tr.probe_rest
    assert (h.move, h.length, h.base, h.amplitude) == (1, length, tr.amplitude, -0.05)  # toward move 1: down
    assert held.due(t1 + 0.1) is None and held.move_start(1) == pytest.approx(t1 + length)
    # Tolerances: 1e-12 is float64 rounding of a degree-9 polynomial of O(1) values (~1e-15 each term); the
    # sample times (approx's default 1e-6 relative) are sums of 2 ms steps, exact only to rounding.
    # the probe: out by the amplitude at half its time, back at its end; P(1/2) = 1/2 for each half's
    # polynomial, so a quarter of the probe time in it is at half the amplitude
    half = 0.5 * tr.probe_time
    assert held.evaluate(t1 + half)[0] == pytest.approx(tr.amplitude - 0.05, abs=1e-12)
    assert held.evaluate(t1 + 0.5 * half)[0] == pytest.approx(tr.amplitude - 0.025, abs=1e-12)
    # P'(1/2) = 630 (1/4)^4: the probe's speed at a quarter of its time
    assert held.evaluate(t1 + 0.5 * half)[1] == pytest.approx(-0.05 * 630.0 / 256.0 / half, rel=1e-12)
    for t in np.arange(t1 + tr.probe_time, t1 + length, 0.01):  # the rest after it
        assert held.evaluate(float(t)) == (tr.amplitude, 0.0, 0.0, 0.0, 0.0)
    for t in np.linspace(t1 + length, t1 + length + tr.move_time + 0.3, 57):  # the move itself, later
        assert held.evaluate(float(t)) == pytest.approx(plain.evaluate(float(t) - length), abs=1e-12)
    for t in np.linspace(0.0, t1, 40):  # before the hold nothing changed
        assert held.evaluate(float(t)) == plain.evaluate(float(t))
    assert held.end_time == pytest.approx(plain.end_time + length)


def test_the_first_move_waits_for_the_first_identification_on_the_probe() -> None:
    s = _run(apply_overrides(Config(), {**HOLD, "estimator.early_update": True, "run.duration": 3.0}))
    (held,) = _events(s, "move_held")
    assert held["t"] == 0.0 and held["move"] == 0 and held["reason"] == "an identification is open"
    first = s.controller.identifications[0]
    assert first.reason == "start" and first.t_start == 0.0  # kept, not restarted: it opened at this sample
    assert first.accepted and first.t_update is not None and first.t_update < 0.5  # on the probe (0 to 0.5 s)
    # within 1 %: the "right" (a probe's estimate is within 0.1-0.5 % at the default noise)
    assert abs(first.omega0_estimate / Config().plant.omega0 - 1.0) < 0.01  # type: ignore[operator]
    summary = s.result().summary
    assert summary["moves"][0]["t_start"] == pytest.approx(1.5)  # 0.5 s probe + 1 s rest
    assert summary["holds"] == [{"move": 0, "t": 0.0, "length": 1.5, "base": 0.0, "amplitude": 0.05}]


def test_without_adaptation_no_move_is_held() -> None:
    s = _run(apply_overrides(Config(), {**HOLD, "controller.adapt": False}))
    assert not _events(s, "move_held") and s.result().summary["moves"][0]["t_start"] == 0.0


def test_after_hold_max_probes_without_an_identification_the_move_starts_and_says_so() -> None:
    # a probe of 1 microradian excites nothing: every identification on it fails
    cfg = apply_overrides(Config(), {"trajectory.hold_probe": 1e-6, "trajectory.hold_max": 2, "trajectory.moves": 2,
                                     "run.duration": 5.0})  # fmt: skip
    s = _run(cfg)
    held = _events(s, "move_held")
    assert [h["move"] for h in held[:2]] == [0, 0] and held[1]["reason"].startswith("the last identification ended")
    (went,) = _events(s, "move_unidentified")
    assert (went["move"], went["holds"], went["t"]) == (0, 2, pytest.approx(3.0))
    # the move restarts the identification on its first sample (the paper's schedule: the move is the
    # excitation), and that window identifies the arm
    idents = s.controller.identifications
    assert [i.reason for i in idents] == ["start", "hold", "move"]  # the second hold retried on its probe
    assert idents[2].t_start == pytest.approx(3.0) and idents[2].accepted
    assert abs(idents[2].omega0_estimate / cfg.plant.omega0 - 1.0) < 0.01  # type: ignore[operator]
    assert s.result().summary["moves"][0]["t_start"] == pytest.approx(3.0)


def test_after_hold_max_failed_probes_later_moves_are_not_held_until_an_identification_is_accepted() -> None:
    # estimator.min_excitation 1 N m: no window is ever excited enough, the moves' own included
    cfg = apply_overrides(Config(), {"trajectory.hold_probe": 1e-6, "trajectory.hold_max": 2, "trajectory.moves": 3,
                                     "estimator.min_excitation": 1.0, "estimator.auto_reidentify": False,
                                     "run.duration": 6.5})  # fmt: skip
    s = _run(cfg)
    assert [h["move"] for h in _events(s, "move_held")] == [0, 0]
    went = _events(s, "move_unidentified")
    assert [(e["move"], e["holds"]) for e in went] == [(0, 2), (1, 2), (2, 2)]  # each says so; none waits
    assert [e["t"] for e in went] == pytest.approx([3.0, 4.5, 6.0])
    # each restarts the identification (each fails: no excitation)
    assert [i.reason for i in s.controller.identifications] == ["start", "hold", "move", "move", "move"]
    assert not any(i.accepted for i in s.controller.identifications)


def test_a_move_that_starts_unidentified_restarts_the_identification_on_it() -> None:
    """bench_trust's soft arms at 5x noise: the 0.05 rad probe's window did not settle (2.5-3.7 rad/s), the move
    went with the guess, the monitor fired only halfway through it, that window did not settle either, and
    the next move lost control (22 of 200 runs more than without the holds). Restarted on the move's first
    sample, the window has all of the move, as on the paper's schedule, and identifies the arm."""
    from flexarm_core.batch import run_batch

    mass = float(np.geomspace(0.001, 1.0, 200)[190])  # 2.96 rad/s
    cfg = apply_overrides(scenario_config("payload-change"), {
        "plant.tip_mass": mass, "sensors.torque_noise_std": 5.0 * Config().sensors.torque_noise_std,
        "run.duration": 10.0, "payload.change_time": None, "run.known_shadow_max": 0.0,
    })  # fmt: skip
    s = _run(cfg, seed=190)
    assert _events(s, "move_unidentified")[0]["move"] == 0  # the premise: the probe did not identify it
    move = [i for i in s.controller.identifications if i.reason == "move"]
    assert move and move[0].accepted, s.controller.identifications
    assert abs(move[0].omega0_estimate / omega0_from_tip_mass(mass) - 1.0) <= 0.02  # type: ignore[operator]
    assert s.result().summary.get("loss_of_control") is None
    # the batch engine runs the same rule
    b = run_batch([cfg], [190])
    assert [d["reason"] for d in b.identifications[0]] == [i.reason for i in s.controller.identifications]


def test_a_move_due_right_after_a_retune_rests_until_the_retune_has_settled() -> None:
    cfg = apply_overrides(Config(), {**HOLD, "estimator.early_update": True, "trajectory.moves": 2,
                                     "run.duration": 5.0})  # fmt: skip
    w = cfg.plant.omega0
    s = _run(cfg, at={2.9: lambda s: s.controller.set_omega0(w, t=s.t, reason="test")})
    rest = [h for h in _events(s, "move_held") if h["move"] == 1]
    (h,) = rest
    assert h["reason"] == "the last retune settles" and h["amplitude"] == 0.0
    assert h["t"] == pytest.approx(3.0) and h["length"] == pytest.approx(cfg.trajectory.probe_rest - 0.1)
    assert s.result().summary["moves"][1]["t_start"] == pytest.approx(3.9)  # probe_rest after the retune


def test_after_a_payload_change_the_next_move_waits_for_the_re_identification_on_a_probe() -> None:
    w_new = 22.0
    cfg = apply_overrides(scenario_config("payload-change"), {"payload.new_tip_mass": tip_mass_from_omega0(w_new)})
    s = _run(cfg)
    change = cfg.payload.change_time
    assert change is not None
    after = [h for h in _events(s, "move_held") if float(h["t"]) > change]  # type: ignore[arg-type]
    assert [h["reason"] for h in after] == ["an identification is open"]  # the residual one, still unsettled
    hold_ids = [i for i in s.controller.identifications if i.reason == "hold"]
    (ident,) = hold_ids
    assert ident.t_start == after[0]["t"] and ident.accepted
    assert abs(ident.omega0_estimate / w_new - 1.0) < 0.01  # type: ignore[operator]  # within 1 %, as above
    summary = result_with_shadow(s).summary
    moved = next(m for m in summary["moves"] if m["t_start"] >= change)
    assert moved["t_start"] == pytest.approx(float(after[0]["t"]) + 1.5)  # type: ignore[arg-type]
    known = summary["simulation_only"]["known_omega0"]
    assert known["payload_move_ratio_to_known"] == moved["simulation_only"]["ratio_to_known"]


def test_the_known_omega0_shadow_runs_the_runs_reference_sample_for_sample() -> None:
    cfg = apply_overrides(scenario_config("payload-change"), {"payload.new_tip_mass": tip_mass_from_omega0(8.0)})
    s = _run(cfg, seed=2)
    holds = s.controller.reference.holds
    assert len(holds) >= 2  # the first move's and the payload move's (a probe or a settling rest)
    cols = s.result().columns
    shadow = shadow_columns(cfg, 2, cols["omega0_true"], until=cfg.run.duration, holds=holds)
    np.testing.assert_array_equal(shadow["theta_t_ref"], cols["theta_t_ref"])
    unheld = shadow_columns(cfg, 2, cols["omega0_true"], until=cfg.run.duration)
    assert not np.array_equal(unheld["theta_t_ref"], cols["theta_t_ref"])  # the replay is what makes it equal


@pytest.mark.parametrize(("key", "bad", "allowed"), [("trajectory.hold_probe", -0.1, r"\[0, 0\.5\] rad"),
                                                     ("trajectory.hold_max", 0, r"\[1, 100\]")])
def test_bad_hold_settings_are_refused_with_the_range(key: str, bad: float, allowed: str) -> None:
    from flexarm_core.config.params import ParamError

    with pytest.raises(ParamError, match=key.replace(".", r"\.") + f".*outside the allowed range {allowed}"):
        apply_overrides(Config(), {key: bad})

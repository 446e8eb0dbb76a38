"""Which controls are enabled when, and that slider spans respect PARAM_SPECS."""

from __future__ import annotations

from typing import Any

import pytest
import viser

from flexarm_core import PARAM_SPECS, Config, ParamError, RunSession
from flexarm_core.run.lifecycle import Step, transition
from web.controls import (
    BUTTONS,
    CHOICE_CONTROLS,
    NEXT_RUN_ONLY,
    PARAM_CONTROLS,
    ClientControls,
    enabled_controls,
    nested,
    nested_value,
    slider_value,
)
from web.fake_source import FakeSource
from web.panel import run_label_text
from web.source import PHASES


@pytest.mark.parametrize("phase", PHASES)
def test_viewer_gets_nothing(phase: str) -> None:
    assert not any(enabled_controls(phase, operator=False, backend="simulated").values())  # type: ignore[arg-type]


def test_phase_table() -> None:
    idle = enabled_controls("idle", operator=True, backend="simulated")
    assert idle["start"] and not idle["stop"] and not idle["payload"] and not idle["reidentify"]
    assert all(idle[c.key] for c in PARAM_CONTROLS) and idle["scenario"]
    running = enabled_controls("running", operator=True, backend="simulated")
    assert running["stop"] and running["payload"] and running["reidentify"] and not running["start"]
    assert not running["scenario"] and not running["reset"]
    assert running["controller.outer_pole"] and not running["plant.tip_mass"]
    fault = enabled_controls("fault", operator=True, backend="simulated")
    # a latched fault allows a reset, an e-stop and choosing the next run's settings, no run command
    assert {k for k, v in fault.items() if v} == {"reset", "estop", "scenario", "mode",
                                                  *(c.key for c in PARAM_CONTROLS),
                                                  *(key for key, _ in CHOICE_CONTROLS)}
    hardware = enabled_controls("running", operator=True, backend="udp-bridge")
    assert not hardware["payload"] and hardware["stop"]


@pytest.mark.parametrize("phase", PHASES)
def test_emergency_stop_always_available_to_operator(phase: str) -> None:
    state = enabled_controls(phase, operator=True, backend="udp-bridge")  # type: ignore[arg-type]
    assert state["estop"] and set(BUTTONS) <= set(state)


@pytest.mark.parametrize("control", PARAM_CONTROLS, ids=lambda c: c.key)
def test_slider_spans_inside_param_specs(control: object) -> None:
    spec = PARAM_SPECS[control.key]  # type: ignore[attr-defined]
    low, high = control.span()  # type: ignore[attr-defined]
    assert spec.low is not None and spec.high is not None
    scale = control.scale  # type: ignore[attr-defined]
    assert spec.low * scale <= low < high <= spec.high * scale  # the span is in the label's unit


def test_nested_keys_round_trip() -> None:
    params = nested("plant.tip_mass", 0.03)
    assert params == {"plant": {"tip_mass": 0.03}}
    assert nested_value(params, "plant.tip_mass") == 0.03 and nested_value(params, "run.duration") is None


@pytest.mark.parametrize("phase", PHASES)
def test_buttons_follow_the_shared_lifecycle_table(phase: str) -> None:
    """The controls do not keep rules of their own: a button is enabled exactly when the
    loop's transition accepts its command in that phase and it does something there."""
    state = enabled_controls(phase, operator=True, backend="simulated")  # type: ignore[arg-type]
    for name in ("start", "stop", "reset", "estop", "payload", "reidentify"):
        step = transition(phase, name)  # type: ignore[arg-type]
        expected = isinstance(step, Step) and not step.does_nothing(phase)  # type: ignore[arg-type]
        assert state[name] == expected, (phase, name, step)


def test_a_slider_is_live_exactly_where_a_running_session_takes_the_change() -> None:
    """Which parameters may change mid-run is one fact, the core's: each slider, moved while a run
    goes on, is enabled iff RunSession.update_params accepts that change (the tip mass aside: its
    mid-run change is the payload control's)."""
    running = enabled_controls("running", operator=True, backend="simulated")
    for control in PARAM_CONTROLS:
        session = RunSession(Config())
        low, high = control.span()
        value = slider_value(control.key, (low + high) / 2)
        try:
            session.update_params({control.key: value})
            accepted = True
        except ParamError:
            accepted = False
        expected = accepted and control.key not in NEXT_RUN_ONLY
        assert running[control.key] == expected == control.live, control.key


class _CustomDefaultsSource(FakeSource):
    """A lab whose next-run defaults are no preset's (the server calls them "custom")."""

    def snapshot(self) -> Any:
        return {**super().snapshot(), "scenario": "custom"}


def test_the_dropdown_names_the_next_run_as_the_status_does() -> None:
    """Idle on defaults that were no preset's, the status said "next: custom" while the dropdown
    showed paper-exp1, and Start then recorded those defaults as a paper-exp1 run."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    source = _CustomDefaultsSource()
    try:
        controls = ClientControls(server.gui, source, operator=True, order=0.0)
        snap = source.snapshot()
        assert run_label_text(snap) == "no run yet · next: custom"
        assert controls.scenario.value == "custom" and "paper-exp1" in controls.scenario.options
        start: Any = controls._start_command()
        assert start["scenario"] == ""  # the defaults as they are, no preset's name
        controls.sync(snap)
        assert controls.scenario.value == "custom"
    finally:
        server.stop()
        source.close()


def test_a_payload_changed_at_rest_says_it_waits_for_a_move() -> None:
    """A tip mass changed from the page with the arm at rest was never re-identified (nothing
    excites the arm) and nothing said why; the page now says so until the arm moves."""
    from tests.web.test_panel import snapshot

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    source = FakeSource()
    try:
        controls = ClientControls(server.gui, source, operator=True, order=0.0)
        rest = {"run_id": "r1", "phase": "running", "theta_t_ref": 1.0, "identifications": []}
        controls.sync(snapshot(**rest, t=5.0))
        controls.sync(snapshot(**rest, t=5.3))  # the reference still for 0.3 s >= REST_S: at rest
        controls._payload()  # what the button's callback does
        controls.sync(snapshot(**rest, t=5.35))
        assert "Payload changed at t = 5.35 s with the arm at rest" in controls.payload_note.content
        assert "not re-identified yet" in controls.payload_note.content
        controls.sync(snapshot(**rest, t=6.0))
        assert "with the arm at rest" in controls.payload_note.content  # still waiting
        controls.sync(snapshot(**{**rest, "theta_t_ref": 1.001}, t=6.1))  # the next move starts
        assert controls.payload_note.content == ""
        controls._payload()  # during a move: the move itself excites the arm, no note
        controls.sync(snapshot(**{**rest, "theta_t_ref": 1.002}, t=6.12))
        assert controls.payload_note.content == ""
    finally:
        server.stop()
        source.close()

"""The typed events (flexarm_core/events.py): each kind's record form, read back, and refused where it is wrong."""

from __future__ import annotations

import dataclasses

import pytest

from flexarm_core import apply_overrides, scenario_config
from flexarm_core.events import (
    EVENT_TYPES,
    KINDS,
    ControlRecovered,
    EmergencyStop,
    Event,
    IdentificationFailed,
    IdentificationStart,
    LossOfControl,
    Omega0Provisional,
    Omega0Update,
    ParamChange,
    PayloadChange,
    ResidualMismatch,
    RunEnd,
    event_from_dict,
)
from flexarm_core.run.session import RunSession

#: one of each kind, with the dict the record holds for it (the keys in the record's order)
SAMPLES: list[tuple[Event, dict[str, object]]] = [
    (IdentificationStart(0.0, reason="start"), {"t": 0.0, "type": "identification_start", "reason": "start"}),
    (IdentificationFailed(1.5, reason="too little excitation"),
     {"t": 1.5, "type": "identification_failed", "reason": "too little excitation"}),
    (Omega0Update(0.52, omega0=15.2, reason="start"),
     {"t": 0.52, "type": "omega0_update", "omega0": 15.2, "reason": "start"}),
    (Omega0Provisional(0.3, omega0=14.0),
     {"t": 0.3, "type": "omega0_provisional", "omega0": 14.0, "reason": "provisional"}),
    (ResidualMismatch(3.1, ratio=-0.4, significance=12.5),
     {"t": 3.1, "type": "residual_mismatch", "ratio": -0.4, "significance": 12.5}),
    (PayloadChange(3.0, tip_mass=0.05, reason="scheduled"),
     {"t": 3.0, "type": "payload_change", "tip_mass": 0.05, "reason": "scheduled"}),
    (EmergencyStop(2.0), {"t": 2.0, "type": "emergency_stop"}),
    (ParamChange(1.0, changes={"controller.outer_pole": 9.0}, reason="command"),
     {"t": 1.0, "type": "param_change", "changes": {"controller.outer_pole": 9.0}, "reason": "command"}),
    (LossOfControl(0.2, trigger="tracking", reason="tip error 0.3 rad", response="stop: 0 V", tip_error_rms=0.3,
                   saturated_fraction=0.5),
     {"t": 0.2, "type": "loss_of_control", "trigger": "tracking", "reason": "tip error 0.3 rad",
      "response": "stop: 0 V", "tip_error_rms": 0.3, "saturated_fraction": 0.5}),
    (ControlRecovered(0.9), {"t": 0.9, "type": "control_recovered"}),
    (RunEnd(6.0, status="finished", fault_reason=None),
     {"t": 6.0, "type": "run_end", "status": "finished", "fault_reason": None}),
]  # fmt: skip


def test_every_kind_has_a_sample_and_a_meaning() -> None:
    assert [event.type for event, _ in SAMPLES] == list(KINDS) == list(EVENT_TYPES)
    assert all(isinstance(event, KINDS[event.type]) for event, _ in SAMPLES)
    assert all(EVENT_TYPES[name].endswith(".") for name in KINDS)  # a docstring's first sentence, not empty


@pytest.mark.parametrize(("event", "record"), SAMPLES, ids=[e.type for e, _ in SAMPLES])
def test_to_dict_is_the_record_and_reads_back(event: Event, record: dict[str, object]) -> None:
    assert list(event.to_dict().items()) == list(record.items())  # the same keys in the same order
    assert event_from_dict(record) == event
    assert list(event_from_dict(event.to_dict()).to_dict().items()) == list(record.items())


def test_an_event_is_frozen() -> None:
    event = Omega0Update(0.5, omega0=15.2, reason="start")
    with pytest.raises(dataclasses.FrozenInstanceError):
        event.omega0 = 9.0  # type: ignore[misc]


def test_an_unknown_type_is_refused_naming_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown event type 'move_held': one of identification_start, "):
        event_from_dict({"t": 0.0, "type": "move_held", "reason": "an identification is open"})
    with pytest.raises(ValueError, match=r"unknown event type None"):
        event_from_dict({"t": 0.0})


def test_a_missing_or_unexpected_field_is_refused_naming_it() -> None:
    with pytest.raises(ValueError, match=r"omega0_update event has the fields t, omega0, reason: missing \['omega0'\]"):
        event_from_dict({"t": 0.5, "type": "omega0_update", "reason": "start"})
    with pytest.raises(ValueError, match=r"missing \['t'\]"):
        event_from_dict({"type": "emergency_stop"})
    with pytest.raises(ValueError, match=r"unexpected \['controller'\]"):
        event_from_dict({"t": 0.5, "type": "omega0_update", "omega0": 15.2, "reason": "start", "controller": {}})


def test_a_runs_events_are_typed_and_its_record_their_dicts() -> None:
    """A payload-change run with an emergency stop: the controller's events are the dataclasses, the summary's
    and the result's the same events as dicts, each read back to its dataclass."""
    config = apply_overrides(scenario_config("payload-change"), {"run.duration": 4.5})  # the change at 3.7 s
    s = RunSession(config, seed=0)
    while s.t < 4.0:
        s.step()
    s.emergency_stop()
    while not s.done:
        s.step()
    r = s.result()
    typed = s.controller.events
    assert all(isinstance(e, Event) for e in typed)
    assert {"identification_start", "payload_change", "emergency_stop"} <= {e.type for e in typed}
    assert r.events == r.summary["events"] == [e.to_dict() for e in typed]
    assert [event_from_dict(e) for e in r.events] == typed

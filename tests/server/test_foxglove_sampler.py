"""LabSampler on a scripted lab: which live messages a run's course gives, each valid against its schema."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jsonschema
import pytest

from flexarm_core import COLUMNS, Config
from flexarm_core.control.plan import PlanCache
from server.live.sampler import EVENTS, IDENTIFICATIONS, SIGNALS, LabSampler, live_channels


class ScriptedLab:
    """The parts of server.lab.LabService the sampler reads, set by the test between polls."""

    def __init__(self) -> None:
        self.sample: dict[str, float] | None = None
        self.identifications: list[dict[str, Any]] = []
        self.closed = False
        self.run_config = Config()
        self.plans = PlanCache()  # the lab's run plans (the sampler's retuned controllers read its tables)
        self.engine = SimpleNamespace(latest=lambda: self.sample)
        self.recorder = SimpleNamespace(run_id_of=lambda serial: "run-1" if serial == 1 else None,
                                        is_open=lambda run_id: not self.closed)
        self.store = SimpleNamespace(metadata=lambda run_id: {"status": "finished", "fault_reason": None},
                                     runs_dir=Path("/nonexistent-flexarm-runs"))  # no param_log.json: no changes

    def at(self, t: float, *, estimate: float = math.nan) -> None:
        self.sample = {"serial": 1.0, **{name: 0.25 for name in COLUMNS}, "t": t, "omega0_estimate": estimate}


def window(t_start: float, reason: str, **kw: Any) -> dict[str, Any]:
    return {"t_start": t_start, "reason": reason, "t_update": None, "omega0_estimate": None, "accepted": False,
            "failure": None, "verdict": None, **kw}


def test_a_runs_course_gives_the_records_kinds_of_messages() -> None:
    lab = ScriptedLab()
    sampler = LabSampler(lab, hold_s=0.0)  # type: ignore[arg-type]
    schemas = {c.topic: json.loads(c.schema) for c in live_channels()}
    got: list[tuple[str, int, dict[str, Any]]] = []

    def poll() -> list[tuple[str, int, dict[str, Any]]]:
        new = [(m.topic, m.log_time_ns, json.loads(m.payload)) for m in sampler.poll()]
        for topic, _, payload in new:
            jsonschema.validate(payload, schemas[topic])
        got.extend(new)
        return new

    assert poll() == []  # before the first run: nothing
    lab.at(0.0)
    lab.identifications = [window(0.0, "start")]
    first = poll()
    assert [(m[0], m[2].get("type")) for m in first] == [(EVENTS, "identification_start"), (SIGNALS, None)]
    assert first[1][2]["identifying"] == 1 and first[1][2]["estimate_ready"] == 0
    assert "omega0_estimate" not in first[1][2]  # NaN is left out, as in the MCAP
    assert poll() == []  # the same sample again: not repeated

    lab.at(0.5, estimate=15.2)
    lab.identifications = [window(0.0, "start", t_update=0.5, omega0_estimate=15.2, accepted=True)]
    update = {m[0] + str(m[2].get("type")): m for m in poll()}
    ev = update[EVENTS + "omega0_update"][2]
    assert ev["t"] == 0.5 and ev["omega0"] == 15.2
    # the paper's (43): outer controller (0.3 s - 25.7)/(s + 30) at omega0 = 15.2; 0.01 and 0.1: its printed digits
    assert ev["controller"]["outer"]["num"] == pytest.approx([0.3, -25.7], abs=0.1)
    assert ev["controller"]["outer"]["den"] == pytest.approx([1.0, 30.0], abs=1e-12)
    assert update[SIGNALS + "None"][2]["identifying"] == 0  # [t_start, t_update): the update's sample is out
    ident = update[IDENTIFICATIONS + "None"]
    assert ident[1] == 500_000_000 and ident[2]["ended_by"] == "update" and ident[2]["t_end"] == 0.5

    lab.at(1.0)
    lab.identifications = [*lab.identifications, window(0.9, "residual")]
    assert [m[2].get("type") for m in poll() if m[0] == EVENTS] == ["identification_start"]
    lab.at(1.2)
    lab.identifications = [*lab.identifications[:1], window(0.9, "residual", failure="insufficient excitation")]
    failed = poll()
    assert [m[2]["type"] for m in failed if m[0] == EVENTS] == ["identification_failed"]
    assert [m[2]["identifying"] for m in failed if m[0] == SIGNALS] == [0]
    assert [(m[2]["ended_by"], m[2]["t_end"]) for m in failed if m[0] == IDENTIFICATIONS] == [("failure", 1.2)]

    lab.closed = True
    end = poll()
    assert [(m[0], m[2]["type"], m[2]["status"]) for m in end] == [(EVENTS, "run_end", "finished")]
    assert poll() == []
    for topic in (EVENTS, SIGNALS, IDENTIFICATIONS):  # each channel's log times never go back
        stamps = [ns for t, ns, _ in got if t == topic]
        assert stamps == sorted(stamps), topic


def test_a_window_still_open_at_the_runs_end_is_closed_by_it() -> None:
    lab = ScriptedLab()
    sampler = LabSampler(lab, hold_s=0.0)  # type: ignore[arg-type]
    lab.at(0.2)
    lab.identifications = [window(0.0, "start")]
    sampler.poll()
    lab.closed = True
    msgs = [(m.topic, json.loads(m.payload)) for m in sampler.poll()]
    assert [(t, p.get("ended_by", p.get("type"))) for t, p in msgs] == [(IDENTIFICATIONS, "run_end"),
                                                                       (EVENTS, "run_end")]


def test_samples_are_held_until_the_identifications_can_have_arrived() -> None:
    lab = ScriptedLab()
    sampler = LabSampler(lab, hold_s=3600.0)  # type: ignore[arg-type]
    lab.at(0.0)
    assert [m.topic for m in sampler.poll()] == []  # no window yet: not published with a guess
    lab.closed = True  # the run's end flushes what is held
    assert [m.topic for m in sampler.poll()] == [SIGNALS, EVENTS]

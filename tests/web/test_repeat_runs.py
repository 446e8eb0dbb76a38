"""Issue 11, run setup: "repeat for demos". A run started with repeat set starts again when it
finishes (N times, or until stopped), with the same start command (the same PARAM_SPECS-checked
parameters); Stop, a fault or an e-stop end the repeats."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import viser

from tests.web.test_panel import snapshot
from web.controls import ClientControls, RepeatPlan, assign_value
from web.fake_source import FakeSource
from web.source import Snapshot, StartCommand


@pytest.fixture
def page() -> Iterator[tuple[ClientControls, FakeSource]]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    source = FakeSource(speed=1.0)
    controls = ClientControls(server.gui, source, operator=True, order=0.0)
    yield controls, source
    source.close()
    server.stop()


def _drive(controls: ClientControls, source: FakeSource, *, until: object, timeout_s: float) -> list[str]:
    """Sync the controls as the dashboard's frame thread does; the run ids seen running, in order."""
    seen: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        snap = source.snapshot()
        if snap["phase"] == "running" and (not seen or seen[-1] != snap["run_id"]):
            seen.append(snap["run_id"])
        controls.sync(snap)
        if until(seen, snap):  # type: ignore[operator]
            return seen
        time.sleep(0.01)
    raise AssertionError(f"timed out; runs seen {seen}")


def test_n_repeats_then_it_stops(page: tuple[ClientControls, FakeSource]) -> None:
    controls, source = page
    assign_value(controls.params["run.duration"], 0.5)
    assign_value(controls.repeat, "n times")
    assign_value(controls.repeats, 2)
    controls._start()  # what the Start button does
    seen = _drive(controls, source, timeout_s=60,
                  until=lambda seen, snap: controls.plan is None and len(seen) >= 1 and snap["phase"] == "stopped")
    time.sleep(0.3)
    assert source.snapshot()["phase"] == "stopped" and source.snapshot()["run_id"] == seen[-1]  # no 4th run
    assert len(seen) == 3  # the first run and two repeats
    assert source.snapshot()["params"]["run"]["duration"] == 0.5  # every repeat with the page's setup


def test_stop_ends_repeat_until_stopped(page: tuple[ClientControls, FakeSource]) -> None:
    controls, source = page
    assign_value(controls.params["run.duration"], 0.5)
    assign_value(controls.repeat, "until stopped")
    controls._start()
    _drive(controls, source, timeout_s=60, until=lambda seen, snap: len(seen) >= 2 and snap["t"] > 0.1)
    source.send({"type": "stop"})
    seen = _drive(controls, source, timeout_s=30, until=lambda seen, snap: snap["phase"] == "stopped")
    for _ in range(50):  # a finished-looking stop would start a third run within a frame or two
        controls.sync(source.snapshot())
        time.sleep(0.01)
    assert controls.plan is None and source.snapshot()["phase"] == "stopped"
    assert source.snapshot()["run_id"] == seen[-1]


def test_once_makes_no_plan(page: tuple[ClientControls, FakeSource]) -> None:
    controls, _source = page
    assert controls.repeat_plan(controls._start_command()) is None


def _snap(phase: str, run_id: str, t: float) -> Snapshot:
    return snapshot(phase=phase, run_id=run_id, t=t)


def test_the_plan_ends_on_a_fault_or_someone_elses_run() -> None:
    command: StartCommand = {"type": "start", "scenario": "paper-exp1", "params": {}, "mode": "fast"}
    plan = RepeatPlan(command, None, 2.0, 0.002, previous_run="r0")
    assert plan.step(_snap("running", "r1", 0.5)) is None and plan.run_id == "r1"
    assert plan.step(_snap("stopped", "r1", 1.998)) == command  # finished: at its duration
    assert plan.step(_snap("running", "r2", 0.1)) is None
    assert plan.step(_snap("fault", "r2", 0.3)) is None and plan.over
    other = RepeatPlan(command, 5, 2.0, 0.002, previous_run="r0")
    other.step(_snap("running", "r1", 0.5))
    assert other.step(_snap("running", "x9", 0.1)) is None and other.over  # started elsewhere

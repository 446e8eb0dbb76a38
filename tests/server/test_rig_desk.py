"""The rig desk's handovers, step by step on an injected clock against a fake loop and a fake health check."""

from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from flexarm_core import Config
from server.io.rig_probe import RigHealth
from server.lab.loop_supervisor import LoopView
from server.rt.engine import EngineError
from server.seats.dashboard import rig_line, seat_rig_line
from server.seats.rig_desk import RETRY_S, RigDesk
from server.settings import Settings

HEALTHY = RigHealth(True, "", 100, 100, 0.0, 0.2)
SILENT = RigHealth(False, "no frames from the rig at 127.0.0.1:9 in 3.0 s", 100, 0, None, None)


class Clock:
    def __init__(self) -> None:
        self.now = 500.0

    def __call__(self) -> float:
        return self.now


class FakeLoop:
    """What the desk asks of the ordinary arm's lab: its phase, start, stop and reset."""

    def __init__(self) -> None:
        self.phase, self.reason = "idle", ""
        self.commands: list[str] = []
        self.starts: list[dict[str, Any]] = []
        self.config = Config()
        self.supervisor = SimpleNamespace(view=self.view)

    def view(self) -> LoopView:
        return LoopView(True, self.phase, 1, self.reason, {"heartbeat": time.monotonic()})  # type: ignore[arg-type]

    def command(self, name: str) -> None:
        self.commands.append(name)
        if name == "stop":
            if self.phase != "running":
                raise EngineError("no run", "conflict")
            self.phase = "stopped"
        elif name == "reset":
            self.phase, self.reason = "idle", ""

    def start_run(self, **kw: Any) -> str:
        if self.phase in ("running", "fault"):
            raise EngineError(f"refused in {self.phase}", "conflict")
        self.starts.append(kw)
        self.phase = "running"
        return f"run-{len(self.starts)}"

    def state(self) -> dict[str, Any]:
        return {"phase": self.phase}


def seat(seat_id: str, tmp: Path) -> Any:
    return SimpleNamespace(id=seat_id, config=Config(), store=tmp / seat_id, student=None)


def make_desk(tmp: Path, health: list[RigHealth]) -> tuple[RigDesk, FakeLoop, Clock, dict[str, Any]]:
    clock, loop = Clock(), FakeLoop()
    seats = {s: seat(s, tmp) for s in ("seat-01", "seat-02")}
    settings = Settings(data_dir=tmp, dashboard_port=0, seats=2, rig_slot_s=10.0, rig_grace_s=30.0)

    def probe(*_: Any, **__: Any) -> RigHealth:
        return health[0]

    desk = RigDesk(settings, loop, seats, clock=clock, probe=probe)  # type: ignore[arg-type]
    return desk, loop, clock, seats


def start(desk: RigDesk, seats: dict[str, Any], seat_id: str, duration_s: float = 60.0) -> str:
    return desk.start_for(seats[seat_id], scenario=None, params=None, mode="realtime", duration_s=duration_s,
                          seed=0)


def test_the_slot_ends_at_its_time_with_the_run_stopped_and_the_next_begins_after_the_check(tmp_path: Path) -> None:
    desk, loop, clock, seats = make_desk(tmp_path, [HEALTHY])
    for s in ("seat-01", "seat-02"):
        desk.queue.join(s)
    desk._tick()
    assert desk.queue.holder().seat_id == "seat-01"  # type: ignore[union-attr]
    clock.now += 2.0
    start(desk, seats, "seat-01")
    assert loop.starts[0]["duration_s"] == pytest.approx(8.0)  # cut to the slot's 8 s left
    with pytest.raises(EngineError, match="held by seat-01 for 8 s more; seat-02 is number 1"):
        start(desk, seats, "seat-02")
    clock.now += 7.99
    for s in ("seat-01", "seat-02"):
        desk.queue.seen(s)  # both pages in contact
    desk._tick()
    assert loop.commands == [] and desk.queue.holder().seat_id == "seat-01"  # type: ignore[union-attr]
    clock.now += 0.02  # past the slot's end: the desk stops the run (the loop had not ended it)
    for s in ("seat-01", "seat-02"):
        desk.queue.seen(s)
    desk._tick()
    assert loop.commands == ["stop"] and loop.phase == "stopped" and desk.queue.holder() is None
    desk._tick()  # the gap: the check passes, the next slot begins
    assert desk.queue.holder().seat_id == "seat-02"  # type: ignore[union-attr]
    handover = desk.handovers[-1]
    assert (handover["from"], handover["to"], handover["stop_sent"]) == ("seat-01", "seat-02", True)
    assert handover["end_lateness_s"] == pytest.approx(0.01)  # the fake clock's step past the end


def test_a_rig_that_fails_its_check_starts_no_slot_until_it_passes_again(tmp_path: Path) -> None:
    health = [SILENT]
    desk, _loop, clock, _seats = make_desk(tmp_path, health)
    desk.queue.join("seat-01")
    desk._tick()
    assert desk.queue.holder() is None and not desk.in_service and "no frames" in str(desk.out_reason)
    waiting = desk.status("seat-01")
    assert waiting["rig"]["in_service"] is False and "no frames" in waiting["rig"]["reason"]
    assert waiting["position"] == 1
    health[0] = HEALTHY
    desk.queue.seen("seat-01")
    desk._tick()  # within RETRY_S: not checked again yet
    assert desk.queue.holder() is None
    clock.now += RETRY_S
    desk.queue.seen("seat-01")
    desk._tick()
    assert desk.in_service and desk.queue.holder().seat_id == "seat-01"  # type: ignore[union-attr]


def test_the_instructors_overview_says_when_the_rig_is_out_of_service_and_who_holds_it(tmp_path: Path) -> None:
    health = [SILENT]
    desk, _loop, clock, _seats = make_desk(tmp_path, health)
    for s in ("seat-01", "seat-02"):
        desk.queue.join(s)
    desk._tick()
    line = rig_line(desk.status(None))
    assert line.startswith("OUT OF SERVICE: ") and "no frames" in line and "2 waiting" in line
    health[0] = HEALTHY
    clock.now += RETRY_S
    for s in ("seat-01", "seat-02"):
        desk.queue.seen(s)
    desk._tick()
    clock.now += 1.0
    # the 10 s slot (make_desk) began at the check, 1 s ago: 0:09 left; seat-02 waits
    assert rig_line(desk.status(None)) == "in service, held by seat-01 for 0:09 more; 1 waiting"


def test_an_e_stop_ends_the_slot_and_no_slot_begins_until_the_instructor_resets(tmp_path: Path) -> None:
    desk, loop, clock, seats = make_desk(tmp_path, [HEALTHY])
    for s in ("seat-01", "seat-02"):
        desk.queue.join(s)
    desk._tick()
    start(desk, seats, "seat-01")
    desk.estopped_by = "seat-02"  # what RigDesk.estop records before the loop's 0 V
    loop.phase, loop.reason = "fault", "emergency stop by operator"
    desk._tick()
    assert desk.queue.holder() is None and "reset" not in loop.commands  # the e-stop is not reset by the desk
    clock.now += 10 * RETRY_S
    desk._tick()
    assert desk.queue.holder() is None
    desk.reset()
    desk._tick()
    assert loop.commands[-1] == "reset" and desk.queue.holder().seat_id == "seat-02"  # type: ignore[union-attr]


def test_a_watchdog_fault_in_a_slot_is_reset_and_the_slot_goes_on_if_the_rig_passes(tmp_path: Path) -> None:
    desk, loop, _clock, seats = make_desk(tmp_path, [HEALTHY])
    desk.queue.join("seat-01")
    desk._tick()
    start(desk, seats, "seat-01")
    loop.phase, loop.reason = "fault", "loop stalled"
    desk._tick()
    assert loop.commands == ["reset"] and desk.queue.holder().seat_id == "seat-01"  # type: ignore[union-attr]
    assert "the slot goes on" in desk.events[-1]["what"]
    start(desk, seats, "seat-01")  # the seat drives the rig again in its slot


def test_an_away_holders_run_is_stopped_and_its_slot_kept_within_the_grace(tmp_path: Path) -> None:
    desk, loop, clock, seats = make_desk(tmp_path, [HEALTHY])
    desk.queue.join("seat-01")
    desk._tick()
    start(desk, seats, "seat-01")
    clock.now += desk.queue.away_s + 0.1
    desk._tick()
    assert loop.phase == "stopped" and desk.queue.holder().seat_id == "seat-01"  # type: ignore[union-attr]
    desk.queue.seen("seat-01")  # back: it starts again
    start(desk, seats, "seat-01")
    assert loop.phase == "running"


def test_an_e_stop_of_the_ordinary_arm_in_a_slot_is_latched_never_reset_by_the_desk(tmp_path: Path) -> None:
    desk, loop, _clock, seats = make_desk(tmp_path, [HEALTHY])
    for s in ("seat-01", "seat-02"):
        desk.queue.join(s)
    desk._tick()
    start(desk, seats, "seat-01")
    loop.phase, loop.reason = "fault", "emergency stop by operator"  # the dashboard's: not through the desk
    desk._tick()
    assert "reset" not in loop.commands and desk.queue.holder() is None and not desk.in_service
    assert desk.estops[-1]["by"].startswith("the ordinary arm's e-stop") and desk.estops[-1]["holder"] == "seat-01"


def test_a_seats_view_shows_its_place_then_its_countdown_with_the_warnings(tmp_path: Path) -> None:
    desk, _loop, clock, _seats = make_desk(tmp_path, [HEALTHY])
    assert seat_rig_line(desk.status("seat-02")).startswith("not in line")
    for s in ("seat-01", "seat-02"):
        desk.queue.join(s)
    desk._tick()
    # seat-01 holds the 10 s slot; seat-02 waits for it and the gap's estimate after it
    wait = desk.status("seat-02")["wait_s"]
    assert seat_rig_line(desk.status("seat-02")) == f"number 1 in line, about 0:{int(wait):02d} to wait"
    assert seat_rig_line(desk.status("seat-01")) == "your slot: 0:10 left"
    first, last = desk.status("seat-01")["slot"]["warnings_s"]  # a short slot's warnings are scaled (rig_queue)
    for s in ("seat-01", "seat-02"):
        desk.queue.seen(s)
    clock.now += 10.0 - first + 0.01
    assert seat_rig_line(desk.status("seat-01")).endswith("left  (ending soon)")
    clock.now += first - last
    assert seat_rig_line(desk.status("seat-01")).endswith("left  (LAST MINUTE: save your run)")


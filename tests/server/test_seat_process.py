"""The class's seats in their own process: every period a seat ran is in its rows, its skips are counted,
its commands never reach the loop process, and a seat's stream reads that seat's rows alone."""

from __future__ import annotations

import dataclasses
import os
import queue
import signal
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flexarm_core import COLUMNS, Config
from flexarm_core.control.plan import prepare_run
from server.rt import messages as m
from server.rt.engine import Engine, EngineError
from server.rt.seat_bank import START_BUSY
from server.rt.seat_process import SEAT_NICE, SeatWorker
from server.rt.seat_shared import SEAT_RING_INDEX, BankSlot, SeatBlocks, SeatRing, SeatSlot
from server.rt.shared import RING_FIELDS, RING_INDEX, PhaseCode
from tests.server.conftest import wait_for

H = 2e-3
SEATS = 30
RUN_PERIODS = 150  # 0.3 s a seat


def seat_config(periods: int) -> Config:
    config = Config()
    return dataclasses.replace(config, run=dataclasses.replace(config.run, sample_time=H, duration=periods * H))


def start_all(commands: queue.Queue[Any], events: queue.Queue[Any], starts: dict[int, m.SeatCommand]) -> list[Any]:
    """Send every start, again while the worker says another seat started in that period; the other events."""
    others: list[Any] = []
    pending = dict(starts)
    for cmd in pending.values():
        commands.put(cmd)
    while pending:
        event = events.get(timeout=30)
        if isinstance(event, m.Ack) and event.req in pending:
            cmd = pending.pop(event.req)
            if not event.ok:
                assert event.key == START_BUSY, event.message
                resent = dataclasses.replace(cmd, req=cmd.req + 1000)
                pending[resent.req] = resent
                commands.put(resent)
        else:
            others.append(event)
    return others


def test_thirty_seats_in_the_seat_process_record_every_period_they_ran() -> None:
    blocks = SeatBlocks.create(SEATS)
    commands: queue.Queue[Any] = queue.Queue()
    events: queue.Queue[Any] = queue.Queue()
    worker = SeatWorker(m.LoopSpec(sample_time_s=H, seats=SEATS, parent_pid=os.getppid()), blocks, commands, events)
    thread = threading.Thread(target=worker.run, daemon=True)
    thread.start()
    config = seat_config(RUN_PERIODS)
    plan = prepare_run(config)
    starts = {i + 1: m.SeatCommand(i + 1, i, m.Start(0, 100 + i, config, "realtime", i, m.BackendSpec(), plan))
              for i in range(SEATS)}
    seen = start_all(commands, events, starts)
    ended: dict[int, m.RunEnded] = {}
    for event in seen:
        if isinstance(event, m.SeatEvent) and isinstance(event.event, m.RunEnded):
            ended[event.seat] = event.event
    while len(ended) < SEATS:
        event = events.get(timeout=60)
        if isinstance(event, m.SeatEvent) and isinstance(event.event, m.RunEnded):
            ended[event.seat] = event.event
    commands.put(m.Shutdown(0))
    thread.join(10)
    assert not thread.is_alive()
    rows, _, lost = blocks.rows_since(0)
    assert lost == 0
    t_col = SEAT_RING_INDEX["t"]
    status = blocks.read_status()
    for seat in range(SEATS):
        mine = rows[rows[:, 0] == seat]
        run = ended[seat]
        assert run.status == "finished" and (mine[:, 1] == 100 + seat).all()
        # every period the seat ran is a row, in order, on its own time grid: a skip moves the seat's
        # time against the clock, never a sample away
        assert len(mine) == run.timing["periods"] == run.extra["samples"] == RUN_PERIODS
        np.testing.assert_allclose(mine[:, t_col], H * np.arange(RUN_PERIODS), rtol=0, atol=1e-12)  # rounding
        assert run.timing["missed"] == status[seat, SeatSlot.MISSED]
    # the skipped periods of every seat add up to the bank's count: none hidden
    assert status[:SEATS, SeatSlot.MISSED].sum() == status[SEATS, BankSlot.MISSED]


def test_a_seats_ring_gives_its_own_rows_in_the_arms_layout_with_its_truth_hidden() -> None:
    blocks = SeatBlocks.create(3)
    width = len(SEAT_RING_INDEX)
    rows = [tuple(float(seat * 100 + k) for k in range(width)) for seat in (0, 2, 1, 2)]
    rows = [(float(seat), *row[1:]) for seat, row in zip((0, 2, 1, 2), rows, strict=True)]
    blocks.push_rows(rows)
    ring = SeatRing(blocks, 2, hidden=("theta_t_true", "omega0_true"))
    assert ring.rows_written() == 4
    got, end, lost = ring.rows_since(0)
    assert (end, lost) == (4, 0) and got.shape == (2, len(RING_FIELDS))
    for out, row in zip(got, (rows[1], rows[3]), strict=True):
        sample = dict(zip(RING_FIELDS, out.tolist(), strict=True))
        assert sample["serial"] == row[1] and np.isnan(sample["lateness_us"])
        for name in COLUMNS:
            expected = np.nan if name in ("theta_t_true", "omega0_true") else row[SEAT_RING_INDEX[name]]
            np.testing.assert_equal(sample[name], expected)
        assert sample["estimator_status"] == row[SEAT_RING_INDEX["estimator_status"]]
        assert out[RING_INDEX["saturated"]] == row[SEAT_RING_INDEX["saturated"]]
    # a stream's reading leaves the records' drain where it was
    assert blocks.bank[BankSlot.ROWS_CONSUMED] == 0
    assert ring.rows_since(end)[0].shape[0] == 0


def test_seat_commands_go_to_the_seat_process_below_the_arm() -> None:
    engine = Engine(m.LoopSpec(sample_time_s=H, seats=2), on_rows=lambda serial, rows: None,
                    on_run_ended=lambda event: None)
    engine.start()
    try:
        link = engine._link
        assert link is not None and link.seats is not None
        seat_pid = link.seats.process.pid
        assert seat_pid != engine.pid
        # the ordinary scheduler (below the arm wherever they meet), below the API, in a session of its own
        assert os.sched_getscheduler(seat_pid) == os.SCHED_OTHER
        if os.getpriority(os.PRIO_PROCESS, 0) <= SEAT_NICE:  # (raising one's nice needs no privilege)
            assert os.getpriority(os.PRIO_PROCESS, seat_pid) == SEAT_NICE
        assert os.getsid(seat_pid) == seat_pid != os.getsid(0)
        autogroup = Path(f"/proc/{seat_pid}/autogroup")
        if autogroup.exists():  # its session's group below the server's too (Linux autogroup scheduling)
            assert autogroup.read_text().split()[-1] == str(SEAT_NICE)
        config = seat_config(5000)
        start = m.Start(0, 1, config, "realtime", 0, m.BackendSpec(), prepare_run(config))
        assert engine.request(lambda req: m.SeatCommand(req, 1, start), timeout_s=30).ok
        blocks = engine.seat_blocks
        assert blocks is not None and blocks.read_status()[1, SeatSlot.PHASE] == PhaseCode.RUNNING
        # the loop process steps no seat: a seat command sent to it straight is refused
        req, (answered, acks, _) = engine._register(None)
        link.commands.put(m.SeatCommand(req, 1, m.Stop(0)))
        assert answered.wait(10) and not acks[0].ok and "runs no class" in acks[0].message
        assert engine.request(lambda req: m.SeatCommand(req, 1, m.Stop(0))).ok
        assert blocks.read_status()[1, SeatSlot.PHASE] == PhaseCode.STOPPED
    finally:
        engine.stop()


def test_a_seat_process_that_dies_closes_the_seats_and_leaves_the_arms_loop_running() -> None:
    died: list[str] = []

    class Hooks:
        def drain(self, blocks: SeatBlocks) -> None:
            pass

        def on_event(self, event: m.SeatEvent) -> None:
            pass

        def on_loop_died(self, reason: str) -> None:
            died.append(reason)

    engine = Engine(m.LoopSpec(sample_time_s=H, seats=1), on_rows=lambda serial, rows: None,
                    on_run_ended=lambda event: None)
    engine.seat_hooks = Hooks()
    engine.start()
    try:
        link = engine._link
        assert link is not None and link.seats is not None
        os.kill(link.seats.process.pid, signal.SIGKILL)
        link.seats.process.join(10)
        wait_for(lambda: died, what="the pump to report the seat process gone")  # it looks every 0.1 s
        assert died == [f"the seat process was killed by signal {signal.SIGKILL.value}"]
        assert engine.alive and engine.seat_blocks is None  # the arm's loop goes on; the seats are gone
        with pytest.raises(EngineError, match="exited before answering"):  # a seat command finds no seat process
            engine.request(lambda req: m.SeatCommand(req, 0, m.Stop(0)))
    finally:
        engine.stop()
    assert died == [f"the seat process was killed by signal {signal.SIGKILL.value}"]  # the stop is no death

"""The seat bank in-process: seats behind their time catch up in bursts, late samples and lag counted; only a
seat past the lag allowed skips periods, every one counted."""

from __future__ import annotations

import dataclasses
import gc
import time
from typing import Any

import pytest

from flexarm_core import Config
from flexarm_core.control.plan import prepare_run
from server.rt import messages as m
from server.rt import seat_bank
from server.rt.seat_bank import BURST, PASS_PERIODS, START_BUSY, SeatBank
from server.rt.seat_shared import SEAT_RING_INDEX, BankSlot, SeatBlocks, SeatSlot
from server.rt.shared import PhaseCode

H = 2e-3
PERIOD_NS = round(H * 1e9)
NO_BUDGET_LIMIT = 1 << 62  # a pass's budget that never runs out [perf_counter_ns]


class Events:
    def __init__(self) -> None:
        self.items: list[Any] = []

    def put(self, item: Any) -> None:
        self.items.append(item)


class StillClock:
    """The bank's clock, held still: a test says how far behind a seat is, whatever the machine's load."""

    def __init__(self) -> None:
        self.now_ns = time.perf_counter_ns()

    def perf_counter_ns(self) -> int:
        return self.now_ns


@pytest.fixture(autouse=True)
def clock(monkeypatch: pytest.MonkeyPatch) -> StillClock:
    still = StillClock()
    monkeypatch.setattr(seat_bank, "time", still)
    return still


@pytest.fixture
def bank() -> SeatBank:
    bank = SeatBank(SeatBlocks.create(2), Events(), sample_time_s=H)
    config = Config()
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, sample_time=H, duration=5.0))
    start = m.Start(0, 7, config, "realtime", 0, m.BackendSpec(), prepare_run(config))
    assert bank.handle(m.SeatCommand(1, 0, start)).ok
    return bank


def behind_by(bank: SeatBank, periods: int) -> None:
    """Put seat 0's time grid ``periods`` periods behind the clock (its due samples since its start)."""
    bank.seats[0].t0_ns = seat_bank.time.perf_counter_ns() - (periods - 1) * PERIOD_NS - PERIOD_NS // 2


def rows_of(bank: SeatBank) -> list[tuple[int, int]]:
    rows, _, lost = bank.blocks.rows_since(0)
    assert lost == 0
    return [(int(r[SEAT_RING_INDEX["seat"]]), int(r[SEAT_RING_INDEX["serial"]])) for r in rows]


def test_a_seat_behind_catches_up_a_burst_a_pass_and_counts_its_late_samples(bank: SeatBank) -> None:
    behind_by(bank, BURST + 10)
    assert bank.step_due(until_ns=NO_BUDGET_LIMIT)  # still owed: pass again at once
    seat = bank.seats[0]
    # the burst's samples are all more than a pass and a period after their time (the newest 10.5 periods)
    assert seat.steps == BURST and seat.late == BURST and seat.missed == 0
    assert rows_of(bank) == [(0, 7)] * BURST  # seat 1 has no run: no row of it
    assert not bank.step_due(until_ns=NO_BUDGET_LIMIT)  # back on the clock
    assert seat.steps == BURST + 10 and seat.missed == 0
    # of the last 10 the newest PASS_PERIODS + 1 are within a pass and a period of their time
    assert seat.late == BURST + 10 - (PASS_PERIODS + 1)
    # its lag is the oldest sample's lateness (the clock stood still)
    assert seat.lag_max_ns == (BURST + 9.5) * PERIOD_NS
    status = bank.blocks.read_status()
    assert status[0, SeatSlot.STEPS] == BURST + 10 and status[1, SeatSlot.PHASE] == PhaseCode.IDLE
    assert status[0, SeatSlot.LATE] == seat.late == bank.blocks.bank[BankSlot.LATE_STEPS]
    assert status[0, SeatSlot.LAG_MAX_US] == seat.lag_max_ns * 1e-3 == bank.blocks.bank[BankSlot.LAG_MAX_US]


def test_a_pass_without_time_left_steps_no_seat_and_says_so(bank: SeatBank) -> None:
    behind_by(bank, 1)
    assert bank.step_due(until_ns=0)  # the pass's budget is already spent: the seat is still owed
    assert bank.seats[0].steps == 0 and rows_of(bank) == []
    assert bank.blocks.bank[BankSlot.SHORT_PERIODS] == 1


def test_a_seat_too_far_behind_skips_down_to_the_lag_allowed_and_counts_every_period(bank: SeatBank) -> None:
    behind = bank.max_lag + 40
    behind_by(bank, behind)
    bank.step_due(until_ns=NO_BUDGET_LIMIT)
    seat = bank.seats[0]
    assert seat.missed == 40 and seat.steps == BURST  # the oldest 40 skipped, the next burst stepped
    assert bank.blocks.bank[BankSlot.MISSED] == 40
    assert bank.blocks.read_status()[0, SeatSlot.MISSED] == 40
    # after the skip the lag is the bound's: its oldest sample half a period short of max_lag periods late
    assert seat.lag_max_ns == (bank.max_lag - 0.5) * PERIOD_NS


def test_a_seat_command_acts_on_that_seat_alone(bank: SeatBank) -> None:
    assert not bank.handle(m.SeatCommand(2, 1, m.Stop(0))).ok  # seat 1 has no run
    assert bank.seats[0].phase == PhaseCode.RUNNING
    assert bank.handle(m.SeatCommand(3, 1, m.EmergencyStop(0))).ok
    assert bank.seats[1].phase == PhaseCode.FAULT and bank.seats[0].phase == PhaseCode.RUNNING
    refused = bank.handle(m.SeatCommand(4, 5, m.Stop(0)))
    assert not refused.ok and "seats are 0 to 1" in refused.message
    assert bank.handle(m.SeatCommand(5, 0, m.Stop(0))).ok
    ended = [e for e in bank.events.items if isinstance(e, m.SeatEvent) and isinstance(e.event, m.RunEnded)]
    assert [(e.seat, e.event.serial, e.event.status) for e in ended] == [(0, 7, "stopped")]


def test_a_seat_run_leaves_no_garbage_for_the_disabled_collector(bank: SeatBank) -> None:
    # the loop process runs with the collector off: a seat's run that left reference cycles would grow it
    gc.collect()
    gc.disable()
    try:
        for _ in range(50):  # seat 0's run (the fixture's), stepped and stopped
            behind_by(bank, bank.seats[0].steps + 2)
            bank.step_due(until_ns=NO_BUDGET_LIMIT)
        assert bank.seats[0].steps == 100
        assert bank.handle(m.SeatCommand(9, 0, m.Stop(0))).ok and bank.seats[0].session is None
        assert gc.collect() == 0
    finally:
        gc.enable()


def test_a_finished_runs_last_rows_are_published_before_its_end_event() -> None:
    # the server closes a seat's record on its RunEnded: a row published after it would be lost
    blocks = SeatBlocks.create(1)
    published_at_end: list[float] = []

    class Watching(Events):
        def put(self, item: Any) -> None:
            if isinstance(item, m.SeatEvent) and isinstance(item.event, m.RunEnded):
                published_at_end.append(blocks.bank[BankSlot.ROWS_WRITTEN])
            super().put(item)

    bank = SeatBank(blocks, Watching(), sample_time_s=H)
    config = dataclasses.replace(Config(), run=dataclasses.replace(Config().run, sample_time=H, duration=0.1))
    assert bank.handle(m.SeatCommand(1, 0, m.Start(0, 3, config, "realtime", 0, m.BackendSpec(), None))).ok
    while bank.seats[0].session is not None:
        behind_by(bank, bank.seats[0].steps + 1)
        bank.step_due(until_ns=NO_BUDGET_LIMIT)
    ended = [e.event for e in bank.events.items if isinstance(e, m.SeatEvent) and isinstance(e.event, m.RunEnded)]
    assert [e.status for e in ended] == ["finished"]
    assert published_at_end == [ended[0].extra["samples"]] == [bank.seats[0].steps]


def test_one_seat_starts_a_period_and_the_next_is_told_to_send_again(bank: SeatBank) -> None:
    # building a seat's run costs 0.5-0.8 ms: thirty in one period would take the arm's deadline
    config = bank.seats[0].session.config if bank.seats[0].session is not None else Config()
    start = m.Start(0, 4, config, "realtime", 1, m.BackendSpec(), None)
    bank._last_start_ns = seat_bank.time.perf_counter_ns()  # a seat has just started (as the fixture's did)
    busy = bank.handle(m.SeatCommand(2, 1, start))
    assert not busy.ok and busy.key == START_BUSY and bank.seats[1].phase == PhaseCode.IDLE
    bank._last_start_ns -= PERIOD_NS  # a period later
    assert bank.handle(m.SeatCommand(3, 1, start)).ok and bank.seats[1].phase == PhaseCode.RUNNING

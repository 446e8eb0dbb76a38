"""Shared memory of a class's seats: one sample ring for all of them, one status row per seat.

The seat process is the only writer, as the loop process is for the ordinary arm (:mod:`server.rt.shared`):

- the *ring*: rows of :data:`SEAT_RING_FIELDS` (the seat's index first), every seat's samples
  interleaved in the order they were stepped; ``bank[ROWS_WRITTEN]`` counts rows ever written.
  At 30 seats and 2 ms that is 15,000 rows a second, so :data:`SEAT_RING_ROWS` holds 8.7 s: the
  server drains it every 0.1 s.
- the *status*: one row of :class:`SeatSlot` per seat, and one *bank* row (:class:`BankSlot`) with
  what the seats cost the loop; guarded by one sequence counter (odd while the loop writes).
"""

from __future__ import annotations

import enum
import multiprocessing as mp
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from flexarm_core.run.record import COLUMNS
from server.rt.shared import RING_FIELDS, RING_INDEX

SEAT_RING_FIELDS: tuple[str, ...] = ("seat", "serial", *COLUMNS, "estimator_status", "saturated")
SEAT_RING_INDEX = {name: i for i, name in enumerate(SEAT_RING_FIELDS)}
SEAT_DATA_SLICE = slice(2, 2 + len(COLUMNS))  # the record.COLUMNS part of a seat ring row
SEAT_RING_ROWS = 1 << 17


class SeatSlot(enum.IntEnum):
    """Columns of a seat's status row (written in this order by one slice: seat_bank.SeatBank._write)."""

    PHASE = 0  # server.rt.shared.Phase
    SERIAL = 1  # the seat's run serial (server-chosen, unique per seat)
    LAST_VOLTAGE = 2
    STEPS = 3  # periods stepped in the current (or last) run
    MISSED = 4  # seat periods skipped in that run: it fell more than seat_bank.MAX_LAG_S behind (counted)
    LATE = 5  # samples in that run stepped in a catch-up burst (more than a pass and a period after their time)
    LAG_MAX_US = 6  # the most a sample of that run was stepped after its time [µs]


class BankSlot(enum.IntEnum):
    """Slots of the bank row: the seats together."""

    SEQ = 0
    ROWS_WRITTEN = 1
    ROWS_CONSUMED = 2  # written by the server's drain
    SEAT_STEPS = 3  # seat steps ever taken
    SEAT_STEP_NS = 4  # their summed cost [ns] (the step and its ring row)
    SHORT_PERIODS = 5  # passes whose budget ran out before every due seat was stepped
    MISSED = 6  # seat periods skipped, all seats, since the seat process started
    LATE_STEPS = 7  # samples stepped in a catch-up burst, all seats (SeatSlot.LATE)
    LAG_MAX_US = 8  # the most a seat's sample was stepped after its time, all seats [µs]


N_SEAT_SLOTS = len(SeatSlot)
N_BANK_SLOTS = len(BankSlot)


@dataclass
class SeatBlocks:
    """The seats' ring and status; picklable at process start (spawn)."""

    seats: int
    ring_raw: Any
    status_raw: Any

    @classmethod
    def create(cls, seats: int) -> SeatBlocks:
        ctx = mp.get_context("spawn")
        return cls(seats, ctx.RawArray("d", SEAT_RING_ROWS * len(SEAT_RING_FIELDS)),
                   ctx.RawArray("d", (seats + 1) * max(N_SEAT_SLOTS, N_BANK_SLOTS)))

    def __post_init__(self) -> None:
        width = max(N_SEAT_SLOTS, N_BANK_SLOTS)
        self.ring = np.frombuffer(self.ring_raw, dtype=np.float64).reshape(SEAT_RING_ROWS, len(SEAT_RING_FIELDS))
        table = np.frombuffer(self.status_raw, dtype=np.float64).reshape(self.seats + 1, width)
        self.table = table
        self.seat_rows = table[: self.seats]
        self.bank = table[self.seats]
        self._written = int(self.bank[BankSlot.ROWS_WRITTEN])  # the writer's count (push_rows)

    def __getstate__(self) -> dict[str, Any]:
        return {"seats": self.seats, "ring_raw": self.ring_raw, "status_raw": self.status_raw}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.seats, self.ring_raw, self.status_raw = state["seats"], state["ring_raw"], state["status_raw"]
        self.__post_init__()

    # writer side (loop) -------------------------------------------------------------
    def push_rows(self, rows: list[tuple[float, ...]]) -> None:
        """Write ``rows`` (one per seat step, :data:`SEAT_RING_FIELDS` each) and publish them: one packing of
        their values into the ring's memory and one shared counter write per pass, before any event that
        follows them. Measured with 30 rows on the shared machine: a row at a time cost 4.6 µs a row,
        numpy's conversion of the pass's tuples 0.6 µs, this packing 0.3 µs."""
        if not rows:
            return
        start = self._written % SEAT_RING_ROWS
        first = min(len(rows), SEAT_RING_ROWS - start)
        _pack(self.ring_raw, start, rows[:first] if first < len(rows) else rows)
        if first < len(rows):
            _pack(self.ring_raw, 0, rows[first:])
        self._written += len(rows)
        self.bank[BankSlot.ROWS_WRITTEN] = self._written

    def begin(self) -> None:
        self.bank[BankSlot.SEQ] += 1

    def end(self) -> None:
        self.bank[BankSlot.SEQ] += 1

    # reader side (server) -----------------------------------------------------------
    def read_status(self) -> np.ndarray:
        """A consistent copy of every seat's row and the bank row, shape (seats + 1, slots)."""
        for _ in range(1000):
            seq = self.bank[BankSlot.SEQ]
            copy = self.table.copy()
            if int(seq) % 2 == 0 and self.bank[BankSlot.SEQ] == seq:
                return copy
        return self.table.copy()

    def rows_written(self) -> int:
        return int(self.bank[BankSlot.ROWS_WRITTEN])

    def rows_since(self, start: int, *, consume: bool = True) -> tuple[np.ndarray, int, int]:
        """Rows written from index ``start`` on: (rows, next start, rows lost to overwrite). ``consume``:
        the records' drain (it says how far it has read); a stream's reading says nothing."""
        end = int(self.bank[BankSlot.ROWS_WRITTEN])
        first = max(start, end - SEAT_RING_ROWS + 1)  # the slot being written next may be torn
        lost = max(first - start, 0)
        if end <= first:
            return np.empty((0, len(SEAT_RING_FIELDS))), end, lost
        rows = self.ring[np.arange(first, end) % SEAT_RING_ROWS].copy()
        overwritten = int(self.bank[BankSlot.ROWS_WRITTEN]) - SEAT_RING_ROWS - first + 1
        if overwritten > 0:  # overwritten while copied: dropped, never returned torn
            rows = rows[overwritten:]
            lost += overwritten
        if consume:
            self.bank[BankSlot.ROWS_CONSUMED] = end
        return rows, end, lost


def _pack(ring_raw: Any, row: int, rows: list[tuple[float, ...]]) -> None:
    """``rows`` into the ring's memory from row ``row`` on (in bounds: the caller splits at the ring's end)."""
    width = len(SEAT_RING_FIELDS)
    struct.pack_into(f"{len(rows) * width}d", ring_raw, row * width * 8, *chain.from_iterable(rows))


class SeatRing:
    """One seat's rows of the seat ring in the ordinary arm's ring layout (:data:`RING_FIELDS`, its
    ``lateness_us`` NaN), ``hidden`` columns NaN: what a telemetry hub streams of that seat alone.
    Positions are the seat ring's (every seat's rows), so a reader's cursor moves with the ring."""

    def __init__(self, blocks: SeatBlocks, index: int, *, hidden: Sequence[str] = ()) -> None:
        self.blocks = blocks
        self.index = index
        self._hidden = [RING_INDEX[name] for name in hidden]

    def rows_written(self) -> int:
        return self.blocks.rows_written()

    def rows_since(self, start: int) -> tuple[np.ndarray, int, int]:
        """This seat's rows written from index ``start`` on: (rows, next start, rows of any seat lost)."""
        rows, end, lost = self.blocks.rows_since(start, consume=False)
        mine = rows[rows[:, 0] == self.index]
        out = np.full((mine.shape[0], len(RING_FIELDS)), np.nan)
        out[:, :-1] = mine[:, 1:]  # serial, record.COLUMNS, estimator status, saturated: the same order
        out[:, self._hidden] = np.nan
        return out, end, lost

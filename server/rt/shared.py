"""Shared memory between the loop process (the only writer) and the server (readers).

Two blocks, both plain ``multiprocessing.RawArray('d')`` (no locks, so the loop
never waits on a reader):

- the *ring*: the last ``RING_ROWS`` samples, one row of :data:`RING_FIELDS`
  per period; ``status[ROWS_WRITTEN]`` counts rows ever written. A reader that
  falls more than a ring behind loses the oldest rows and is told how many.
- the *status*: phase together with the serial of the run it belongs to, timing figures, guarded by a sequence counter
  (odd while the loop writes), read with :meth:`SharedBlocks.read_status`.
- the *control* block, the one the server writes and the loop only reads (:class:`C`): the
  e-stop request counter and the API's heartbeat. The loop looks at it every period, so an
  e-stop reaches it without a queue, a pickle or a feeder thread of the server.
"""

from __future__ import annotations

import enum
import multiprocessing as mp
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_core.run.lifecycle import Phase as LifePhase
from flexarm_core.run.record import COLUMNS

RING_FIELDS: tuple[str, ...] = ("serial", *COLUMNS, "estimator_status", "saturated", "lateness_us")
RING_INDEX = {name: i for i, name in enumerate(RING_FIELDS)}
DATA_SLICE = slice(1, 1 + len(COLUMNS))  # the record.COLUMNS part of a ring row
RING_ROWS = 1 << 16  # 131 s at 2 ms

ESTIMATOR_STATUS = ("not_ready", "ready", "frozen", "failed")
ESTIMATOR_CODE = {name: float(i) for i, name in enumerate(ESTIMATOR_STATUS)}


class PhaseCode(enum.IntEnum):
    """The loop's phase as a status-block number (names: :data:`flexarm_core.run.lifecycle.PHASES`)."""

    IDLE = 0
    RUNNING = 1
    STOPPED = 2
    FAULT = 3


PHASE_NAMES: dict[PhaseCode, LifePhase] = {PhaseCode.IDLE: "idle", PhaseCode.RUNNING: "running",
                                       PhaseCode.STOPPED: "stopped", PhaseCode.FAULT: "fault"}


class S(enum.IntEnum):
    """Slots of the status block."""

    SEQ = 0
    PHASE = 1
    SERIAL = 2
    FAST = 3
    TOTAL_PERIODS = 4
    TOTAL_MISSED = 5
    PERIODS = 6  # of the current (or last) run
    MISSED = 7
    P50_US = 8
    P99_US = 9
    P999_US = 10
    MAX_US = 11
    LAST_VOLTAGE = 12
    ROWS_WRITTEN = 13
    HEARTBEAT = 14  # loop's monotonic clock, s
    SAMPLE_TIME = 15
    ROWS_CONSUMED = 16  # written by the recorder; fast mode waits when the ring is full
    WATCHDOG_BAD = 17  # consecutive bad periods
    FRAMES_ACCEPTED = 18  # hardware bridge datagrams since the backend opened (server.io.frame_filter)
    FRAMES_TRUNCATED = 19
    FRAMES_MALFORMED = 20
    FRAMES_DUPLICATE = 21
    FRAMES_STALE = 22
    NON_FINITE_READS = 23  # measurements with NaN/inf, replaced by the last good one
    LOSS_OF_CONTROL = 24  # of the current (or last) run: RunSession.control_code (0 held, 1 lost now, 2 regained)
    ESTOPS_DONE = 25  # the control block's C.ESTOPS_REQUESTED the loop has carried out (0 V written)
    ESTOP_AT = 26  # loop's monotonic clock [s] when it wrote the 0 V of the latest e-stop
    ESTOP_T = 27  # run time [s] of the latest e-stop, NaN when no run was live
    ESTOP_DRIVEN = 28  # 1 when the latest e-stop zeroed an open backend, 0 when nothing was driven


class C(enum.IntEnum):
    """Slots of the control block (server writes, loop reads)."""

    ESTOPS_REQUESTED = 0  # incremented by each e-stop request (server.rt.engine.Engine.estop_request)
    API_HEARTBEAT = 1  # the API's event loop's monotonic clock [s]; 0 = no API beats (no rule applies)


N_STATUS = len(S)
N_CONTROL = len(C)
REASON_BYTES = 512


@dataclass
class SharedBlocks:
    """The two blocks; picklable at process start (spawn)."""

    ring_raw: Any
    status_raw: Any
    reason_raw: Any  # the fault reason, UTF-8, written before the phase changes to fault
    control_raw: Any  # the control block (C): written by the server only

    @classmethod
    def create(cls) -> SharedBlocks:
        ctx = mp.get_context("spawn")
        return cls(ctx.RawArray("d", RING_ROWS * len(RING_FIELDS)), ctx.RawArray("d", N_STATUS),
                   ctx.RawArray("c", REASON_BYTES), ctx.RawArray("d", N_CONTROL))

    def __post_init__(self) -> None:
        self.ring = np.frombuffer(self.ring_raw, dtype=np.float64).reshape(RING_ROWS, len(RING_FIELDS))
        self.status = np.frombuffer(self.status_raw, dtype=np.float64)
        self.control = np.frombuffer(self.control_raw, dtype=np.float64)

    def __getstate__(self) -> dict[str, Any]:
        return {"ring_raw": self.ring_raw, "status_raw": self.status_raw,
                "reason_raw": self.reason_raw, "control_raw": self.control_raw}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.ring_raw = state["ring_raw"]
        self.status_raw = state["status_raw"]
        self.reason_raw = state["reason_raw"]
        self.control_raw = state["control_raw"]
        self.__post_init__()

    # writer side (loop) -------------------------------------------------------------
    def push_row(self, row: tuple[float, ...]) -> None:
        written = int(self.status[S.ROWS_WRITTEN])
        self.ring[written % RING_ROWS] = row
        self.status[S.ROWS_WRITTEN] = written + 1

    def set_reason(self, text: str) -> None:
        self.reason_raw.value = text.encode("utf-8", "replace")[: REASON_BYTES - 1]

    def reason(self) -> str:
        return bytes(self.reason_raw.value).decode("utf-8", "replace")

    def begin_status(self) -> None:
        self.status[S.SEQ] += 1

    def end_status(self) -> None:
        self.status[S.SEQ] += 1

    # reader side (server) -----------------------------------------------------------
    def read_status(self) -> np.ndarray:
        """A consistent copy of the status block (retries while the loop is mid-write)."""
        for _ in range(1000):
            seq = self.status[S.SEQ]
            copy = self.status.copy()
            if int(seq) % 2 == 0 and self.status[S.SEQ] == seq:
                return copy
        return self.status.copy()

    def rows_written(self) -> int:
        return int(self.status[S.ROWS_WRITTEN])

    def rows_since(self, start: int) -> tuple[np.ndarray, int, int]:
        """Rows written from index ``start`` on: (rows, next start, rows lost to overwrite)."""
        end = int(self.status[S.ROWS_WRITTEN])
        first = max(start, end - RING_ROWS + 1)  # the slot being written next may be torn
        lost = first - start
        if end <= first:
            return np.empty((0, len(RING_FIELDS))), end, max(lost, 0)
        idx = np.arange(first, end) % RING_ROWS
        rows = self.ring[idx].copy()
        # a row overwritten while we copied is dropped rather than returned torn
        overwritten = int(self.status[S.ROWS_WRITTEN]) - RING_ROWS - first + 1
        if overwritten > 0:
            rows = rows[overwritten:]
            lost += overwritten
        return rows, end, lost

    def latest_row(self) -> np.ndarray | None:
        written = int(self.status[S.ROWS_WRITTEN])
        return None if written == 0 else self.ring[(written - 1) % RING_ROWS].copy()

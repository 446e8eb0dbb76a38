"""The run recorder: one record per run serial, written outside every shared lock.

The pump hands it samples and the run's end; request threads add parameter-log entries.
Its lock guards only the bookkeeping (which serial is which record); each record's file
I/O is serialized by that record's own lock, so ``state()`` and the stream never wait on
an fsync, and a record that is closing does not keep the next run from starting.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.records.store import RunStore, RunWriter, utc_now

SYNC_EVERY_S = 1.0  # fsync of the sample file; os.write every pump period already survives a kill

RowListener = Callable[[int, str, np.ndarray], None]


@dataclass
class ActiveRun:
    run_id: str
    writer: RunWriter
    mode: str
    param_log: list[dict[str, Any]]
    last_sync: float = 0.0
    store: RunStore | None = None  # where the record is, when not the recorder's own store (a seat's rig run)
    io: threading.Lock = field(default_factory=threading.Lock)


class RunRecords:
    """Records of the runs of one server, keyed by the run serial the loop publishes.

    ``closing_facts(mode)`` returns metadata added to every closed record (scheduler, rows lost).
    """

    def __init__(self, store: RunStore, *, closing_facts: Callable[[str], dict[str, Any]]) -> None:
        self.store = store
        self.closing_facts = closing_facts
        #: extra consumers of each batch of samples (the dashboard's telemetry buffer)
        self.row_listeners: list[RowListener] = []
        self._lock = threading.Lock()
        self._closed = threading.Condition(self._lock)
        self._active: dict[int, ActiveRun] = {}
        self._run_ids: dict[int, str] = {}  # every serial of this server (a few hundred bytes a run)
        self._modes: dict[int, str] = {}
        self.last_run_id: str | None = None

    # ---- lookups ----
    def run_id_of(self, serial: int) -> str | None:
        with self._lock:
            return self._run_ids.get(serial) if serial else self.last_run_id

    def mode_of(self, serial: int) -> str | None:
        with self._lock:
            return self._modes.get(serial)

    def live_serials(self) -> list[int]:
        with self._lock:
            return list(self._active)

    def is_open(self, run_id: str) -> bool:
        with self._lock:
            return any(a.run_id == run_id for a in self._active.values())

    # ---- a run's life ----
    def open(self, serial: int, run_id: str, *, params: dict[str, Any], metadata: dict[str, Any],
             mode: str, store: RunStore | None = None) -> None:
        """Open run ``serial``'s record, in ``store`` (default: the recorder's own)."""
        writer = (store or self.store).create(run_id, params=params, metadata=metadata)  # I/O before the lock
        with self._lock:
            self._active[serial] = ActiveRun(run_id, writer, mode, [], time.monotonic(), store=store)
            self._run_ids[serial], self._modes[serial] = run_id, mode

    def confirm(self, serial: int) -> None:
        """The loop accepted the run: it is the last run from now on."""
        with self._lock:
            self.last_run_id = self._run_ids.get(serial, self.last_run_id)

    def discard(self, serial: int) -> None:
        """The loop refused the run: delete its empty record."""
        with self._lock:
            active = self._active.pop(serial, None)
            self._run_ids.pop(serial, None)
            self._modes.pop(serial, None)
        if active is not None:
            active.writer.close()
            (active.store or self.store).delete(active.run_id)

    def append(self, serial: int, rows: np.ndarray) -> None:
        with self._lock:
            active = self._active.get(serial)
        if active is None:
            return
        for listener in self.row_listeners:
            listener(serial, active.run_id, rows)
        with active.io:
            active.writer.append(rows)
            now = time.monotonic()
            if now - active.last_sync >= SYNC_EVERY_S:
                active.writer.sync()
                active.last_sync = now

    def log_param(self, serial: int, entry: dict[str, Any]) -> None:
        with self._lock:
            active = self._active.get(serial)
        if active is None:
            return
        with active.io:
            active.param_log.append(entry)
            active.writer.write_json("param_log.json", active.param_log)

    def close(self, serial: int, status: str, reason: str | None, *, timing: dict[str, Any] | None = None,
              param_log: list[dict[str, Any]] | None = None, summary: dict[str, Any] | None = None,
              voltage_at_end: float | None = None) -> None:
        """Close run ``serial``'s record with ``status`` (finished, stopped, fault, failed, interrupted)."""
        with self._lock:
            active = self._active.get(serial)
        if active is None:
            return
        with active.io:
            writer = active.writer
            writer.write_json("param_log.json", param_log or active.param_log)
            if summary:
                writer.write_json("summary.json", summary)
            writer.update_metadata(status=status, ended=utc_now(), fault_reason=reason, timing=timing,
                                   voltage_at_end=voltage_at_end,  # None: the loop did not report it
                                   **self.closing_facts(active.mode))
            writer.close()
        with self._lock:
            self._active.pop(serial, None)
            self._closed.notify_all()

    def close_all(self, status: str, reason: str) -> None:
        for serial in self.live_serials():
            self.close(serial, status, reason)

    def wait_closed(self, run_id: str, *, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._closed:
            while any(a.run_id == run_id for a in self._active.values()):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._closed.wait(left)
        return True

"""An in-memory :class:`~web.records.RecordLibrary` for the fake source (tests, development).

:class:`web.fake_source.FakeSource` adds each run here when it ends (finished, stopped or
e-stopped), with the labels it started with; the newest :data:`KEEP_RECORDS` are kept.
"""

from __future__ import annotations

import datetime as dt
import secrets
import threading
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from web.records import (
    MAX_REPLAY_ROWS,
    PAGE_SIZE,
    Decimator,
    RecordedRun,
    RecordError,
    RecordPage,
    RecordSummary,
    check_max_rows,
    check_page,
    final_omega0,
    run_facts,
    stride_for,
)
from web.source import TELEMETRY_COLUMNS, FloatArray, Identification, RunLabels

KEEP_RECORDS = 20


class FakeRecordLibrary:
    """Records of a :class:`~web.fake_source.FakeSource`, newest first."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._runs: list[RecordedRun] = []  # oldest first

    def add(self, labels: RunLabels, columns: dict[str, FloatArray], *, status: str, outcome: str,
            identifications: list[Identification], params: dict[str, dict[str, object]],
            payload_events: Sequence[Mapping[str, Any]] = ()) -> str:
        """Record a run that ended; returns its record id (a store-like ``YYYYmmddTHHMMSS-xxxxxx``)."""
        now = dt.datetime.now(dt.UTC)
        run_id = f"{now:%Y%m%dT%H%M%S}-{secrets.token_hex(3)}"
        t = columns["t"]
        summary: RecordSummary = {
            "run_id": run_id, "created": now.isoformat(timespec="milliseconds"), "kind": "live",
            "scenario": labels["scenario"], "mode": labels["mode"], "method": labels["method"],
            "adapt": labels["adapt"], "duration_s": float(t[-1]) if len(t) else 0.0,
            "omega0_final": final_omega0(columns["omega0_used"]), "status": status, "outcome": outcome,
            "samples": len(t),
            **run_facts(params, identifications=[dict(i) for i in identifications],  # type: ignore[typeddict-item]
                        payload_events=payload_events)}  # (a fake's windows carry no verdict)
        run = RecordedRun(summary=summary, labels={**labels, "run_id": run_id},
                          columns={name: np.asarray(columns[name], dtype=np.float64) for name in TELEMETRY_COLUMNS},
                          identifications=list(identifications), params=params)
        with self._lock:
            self._runs.append(run)
            del self._runs[:-KEEP_RECORDS]
        return run_id

    def page(self, *, offset: int = 0, limit: int = PAGE_SIZE) -> RecordPage:
        check_page(offset, limit)
        with self._lock:
            newest_first = self._runs[::-1]
        return {"records": [dict(r.summary) for r in newest_first[offset:offset + limit]],  # type: ignore[misc]
                "offset": offset, "total": len(newest_first)}

    def load(self, run_id: str, *, max_rows: int = MAX_REPLAY_ROWS) -> RecordedRun:
        check_max_rows(max_rows)
        with self._lock:
            run = next((r for r in self._runs if r.summary["run_id"] == run_id), None)
        if run is None:
            raise RecordError(f"no record {run_id!r} in the fake source's records")
        n = len(run.columns["t"])
        if n <= max_rows:
            return run
        decimator = Decimator(stride_for(n, max_rows))
        decimator.feed(np.column_stack([run.columns[name] for name in TELEMETRY_COLUMNS]))
        rows = decimator.rows(len(TELEMETRY_COLUMNS))
        return RecordedRun(summary=run.summary, labels=run.labels, identifications=run.identifications,
                           params=run.params, backend=run.backend, stride=decimator.stride,
                           columns={name: np.ascontiguousarray(rows[:, i]) for i, name in enumerate(TELEMETRY_COLUMNS)})

"""The run store as the dashboard's :class:`web.records.RecordLibrary`.

:meth:`StoreRecordLibrary.page` pages over the store's ids (names only, newest first: no file is
opened for records outside the page) and reads each listed record's metadata, parameters and
summary. :meth:`StoreRecordLibrary.load` reads a record's samples in chunks of whole rows
(:func:`server.records.reader.iter_rows`) and keeps every ``stride``-th row, so a replay holds at
most ``max_rows`` rows however long the run; the last few loads are cached (records of closed
runs never change; a live one is read again).
"""

from __future__ import annotations

import math
import os
import threading
from collections import OrderedDict
from typing import Any

import numpy as np

from flexarm_core.run.record import COLUMNS
from server.records.atomic import read_json
from server.records.reader import VALUE_BYTES, iter_rows, record_width
from server.records.store import SAMPLES, RunStore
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
from web.source import TELEMETRY_COLUMNS, FloatArray, Identification, RunLabels, monitor_threshold

_COL = {name: i for i, name in enumerate(COLUMNS)}
CACHED_RECORDS = 4  # 4 x 24 000 rows x 8 columns x 8 B = 6 MB at most
CHUNK_ROWS = 8192  # rows read per step: 8192 x 11 x 8 B = 0.7 MB


def _nested(params: dict[str, Any], group: str, name: str) -> Any:
    value = params.get(group)
    return value.get(name) if isinstance(value, dict) else None


def _float_or_none(value: Any) -> float | None:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def outcome_text(meta: dict[str, Any], summary: dict[str, Any] | None, *, adapts: bool) -> str:
    """How the run ended, in a few words: its status, the fault's reason, an e-stop, a loss of
    control, or that the last identification of a run that ``adapts`` was not accepted (a
    fixed-omega0 run never accepts one: that is no news)."""
    status = str(meta.get("status") or "unknown")
    if status == "fault":
        return f"fault: {meta.get('fault_reason') or 'no reason recorded'}"
    if status == "interrupted":
        return "interrupted (the server stopped)"
    if status == "running":
        return "running"
    words = [status]
    summary = summary or {}
    if summary.get("emergency_stopped"):
        words.append("e-stopped")
    if summary.get("loss_of_control"):
        words.append("loss of control")
    idents = summary.get("identifications") or []
    if adapts and idents and not idents[-1].get("accepted", True):
        words.append("last identification not accepted")
    return ", ".join(words)


class StoreRecordLibrary:
    """:class:`web.records.RecordLibrary` over a :class:`RunStore`."""

    def __init__(self, store: RunStore) -> None:
        self.store = store
        self._lock = threading.Lock()
        self._cache: OrderedDict[tuple[str, int], RecordedRun] = OrderedDict()

    # ---- listing ----
    def page(self, *, offset: int = 0, limit: int = PAGE_SIZE) -> RecordPage:
        check_page(offset, limit)
        ids = self.store.ids()  # newest first, from the names alone
        records = [s for s in (self._summary_of(run_id) for run_id in ids[offset:offset + limit]) if s is not None]
        return {"records": records, "offset": offset, "total": len(ids)}

    def _read(self, run_id: str) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any] | None] | None:
        meta = self.store.metadata(run_id)
        if meta is None:
            return None
        directory = self.store.runs_dir / run_id
        try:
            params = read_json(directory / "params.json")
        except (OSError, ValueError):
            params = {}
        try:
            summary = read_json(directory / "summary.json") if (directory / "summary.json").is_file() else None
        except (OSError, ValueError):
            summary = None
        return meta, params, summary

    def _summary_of(self, run_id: str) -> RecordSummary | None:
        read = self._read(run_id)
        if read is None:
            return None
        meta, params, summary = read
        return self._summary(run_id, meta, params, summary)

    def _summary(self, run_id: str, meta: dict[str, Any], params: dict[str, Any],
                 summary: dict[str, Any] | None) -> RecordSummary:
        omega0 = _float_or_none((summary or {}).get("omega0_final"))
        if omega0 is None:  # live or cut: the last recorded row says what the controller used
            omega0 = self._last_value(run_id, "omega0_used")
        adapt = _nested(params, "controller", "adapt")
        duration = _float_or_none((summary or {}).get("duration"))
        if duration is None and meta.get("sample_time") and meta.get("samples"):
            duration = float(meta["sample_time"]) * int(meta["samples"])
        method = _nested(params, "estimator", "method")
        return {
            "run_id": run_id, "created": str(meta.get("created") or ""), "kind": str(meta.get("kind") or "live"),
            "scenario": meta.get("scenario"), "mode": str(meta.get("mode") or "realtime"),
            "method": None if method is None else str(method), "adapt": None if adapt is None else bool(adapt),
            "duration_s": duration, "omega0_final": omega0, "status": str(meta.get("status") or "unknown"),
            "outcome": outcome_text(meta, summary, adapts=adapt is not False), "samples": int(meta.get("samples") or 0),
            **run_facts(params, identifications=(summary or {}).get("identifications") or [],  # type: ignore[typeddict-item]
                        payload_events=[e for e in (summary or {}).get("events") or []
                                        if e.get("type") == "payload_change"]),
        }

    def _last_value(self, run_id: str, column: str) -> float | None:
        """``column`` of the record's last whole row (one read of one row)."""
        path = self.store.runs_dir / run_id / SAMPLES
        try:
            width = record_width(path) or len(COLUMNS)  # an older record's own layout
            row_bytes = VALUE_BYTES * width
            with open(path, "rb") as fh:
                rows = os.fstat(fh.fileno()).st_size // row_bytes
                if rows == 0:
                    return None
                fh.seek((rows - 1) * row_bytes)
                row = np.frombuffer(fh.read(row_bytes), dtype="<f8")
        except (OSError, ValueError):
            return None
        if row.size != width or _COL[column] >= width:
            return None
        return _float_or_none(row[_COL[column]])

    # ---- loading ----
    def load(self, run_id: str, *, max_rows: int = MAX_REPLAY_ROWS) -> RecordedRun:
        check_max_rows(max_rows)
        if run_id not in self.store.ids():
            raise RecordError(f"no record {run_id!r} in {self.store.runs_dir}")
        read = self._read(run_id)
        if read is None:
            raise RecordError(f"record {run_id!r} cannot be read")
        meta, params, summary = read
        key = (run_id, max_rows)
        closed = meta.get("status") != "running"
        with self._lock:
            cached = self._cache.get(key)
            if cached is not None and closed:
                self._cache.move_to_end(key)
                return cached
        run = self._load(run_id, meta, params, summary, max_rows=max_rows)
        if closed:
            with self._lock:
                self._cache[key] = run
                while len(self._cache) > CACHED_RECORDS:
                    self._cache.popitem(last=False)
        return run

    def _load(self, run_id: str, meta: dict[str, Any], params: dict[str, Any], summary: dict[str, Any] | None,
              *, max_rows: int) -> RecordedRun:
        n_rows = int(meta.get("samples") or 0)
        decimator = Decimator(stride_for(n_rows, max_rows))
        taken = 0
        for chunk in iter_rows(self.store.runs_dir / run_id / SAMPLES, columns=len(COLUMNS), chunk_rows=CHUNK_ROWS):
            chunk = chunk[: max(0, n_rows - taken)]  # a live run grew since its count was taken
            taken += chunk.shape[0]
            decimator.feed(chunk)
            if taken >= n_rows:
                break
        rows = decimator.rows(len(COLUMNS))
        columns: dict[str, FloatArray] = {name: np.ascontiguousarray(rows[:, _COL[name]])
                                          for name in TELEMETRY_COLUMNS if name in _COL}
        # the tip as the dashboard draws it: true in simulation, eq (30) on hardware (as live)
        true_tip = rows[:, _COL["theta_t_true"]]
        columns["theta_t"] = np.where(np.isfinite(true_tip), true_tip, rows[:, _COL["theta_t"]])
        record = self._summary(run_id, meta, params, summary)
        if record["omega0_final"] is None:
            record["omega0_final"] = final_omega0(columns["omega0_used"])
        return RecordedRun(summary=record, labels=self._labels(run_id, meta, params), columns=columns,
                           identifications=_identifications(summary), params=params,
                           backend="simulated" if meta.get("backend") in ("sim", "simulated") else "udp-bridge",
                           stride=decimator.stride)

    @staticmethod
    def _labels(run_id: str, meta: dict[str, Any], params: dict[str, Any]) -> RunLabels:
        omega0_initial = _float_or_none(_nested(params, "controller", "omega0_initial"))
        threshold = _float_or_none(_nested(params, "estimator", "residual_threshold"))
        adapt = bool(_nested(params, "controller", "adapt"))
        return {"run_id": run_id, "scenario": meta.get("scenario"),
                "mode": "fast" if meta.get("mode") == "fast" else "realtime",
                "method": str(_nested(params, "estimator", "method") or "?"),
                "adapt": adapt,
                "omega0_initial": omega0_initial if omega0_initial is not None else math.nan,
                "residual_threshold": None if threshold is None else monitor_threshold(
                    adapt, bool(_nested(params, "estimator", "auto_reidentify")), threshold)}


def _identifications(summary: dict[str, Any] | None) -> list[Identification]:
    out: list[Identification] = []
    for w in (summary or {}).get("identifications") or []:
        t_start = _float_or_none(w.get("t_start"))
        if t_start is None:
            continue
        out.append({"t_start": t_start, "t_update": _float_or_none(w.get("t_update")),
                    "omega0_estimate": _float_or_none(w.get("omega0_estimate"))})
    return out

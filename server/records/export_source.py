"""What every export reads: a record (a run directory or an in-memory RunResult) as one source.

A :class:`RecordSource` holds the small JSON parts in memory (metadata, parameters, the
parameter-change log, the summary) and yields the samples in chunks of whole rows, so
that the exporters never hold the whole record. :func:`timeline` turns the controller's
events, the parameter changes and the run's end into one time-ordered list, each
retune (``omega0_update``) with the controller coefficients in use after it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_core import Config, ParamError, RunResult, apply_overrides
from flexarm_core.config.params import config_to_nested
from flexarm_core.control.plan import PlanCache
from flexarm_core.control.tuning import transfer_functions_at
from flexarm_core.run.configure import config_from_nested
from flexarm_core.run.record import COLUMNS
from server.jsonsafe import json_safe
from server.records.atomic import read_json
from server.records.reader import VALUE_BYTES, iter_rows, record_width

SAMPLES = "samples.f64"


@dataclasses.dataclass
class RecordSource:
    """One run's record, samples read lazily.

    Attributes
    ----------
    metadata, params, param_log, summary
        As in the record's JSON files (``summary`` None while a run is live or if it was cut).
    rows : callable
        ``rows(chunk_rows)`` iterates the samples as arrays of whole rows in ``COLUMNS`` order;
        callable several times (each call reads from the start).
    n_rows : int
        Whole rows in the record when it was opened.
    """

    metadata: dict[str, Any]
    params: dict[str, Any]
    param_log: list[dict[str, Any]]
    summary: dict[str, Any] | None
    rows: Callable[[int], Iterator[np.ndarray]]
    n_rows: int

    def column(self, index: int, *, chunk_rows: int = 65536) -> np.ndarray:
        """Column ``index`` of ``COLUMNS`` as one array (8 bytes x rows): one pass over the samples."""
        out = np.empty(self.n_rows)
        at = 0
        for chunk in self.rows(chunk_rows):
            n = min(chunk.shape[0], self.n_rows - at)
            out[at:at + n] = chunk[:n, index]
            at += n
        return out[:at]


def from_run_dir(run_dir: Path) -> RecordSource:
    """The record in ``run_dir`` (``<data-dir>/runs/<id>``); raises FileNotFoundError if it is not one."""
    run_dir = Path(run_dir)
    meta = read_json(run_dir / "metadata.json")
    samples = run_dir / SAMPLES
    n_rows = samples.stat().st_size // (VALUE_BYTES * (record_width(samples) or len(COLUMNS)))  # its own layout
    summary_path, log_path = run_dir / "summary.json", run_dir / "param_log.json"
    params_path = run_dir / "params.json"

    def rows(chunk_rows: int) -> Iterator[np.ndarray]:
        taken = 0
        for chunk in iter_rows(samples, columns=len(COLUMNS), chunk_rows=chunk_rows):
            if taken >= n_rows:  # a live run grew since: keep the rows counted at opening
                return
            chunk = chunk[: n_rows - taken]
            taken += chunk.shape[0]
            yield chunk

    return RecordSource(
        metadata={**meta, "samples": n_rows},
        params=read_json(params_path) if params_path.is_file() else {},
        param_log=read_json(log_path) if log_path.is_file() else [],
        summary=read_json(summary_path) if summary_path.is_file() else None,
        rows=rows, n_rows=n_rows,
    )


def from_result(result: RunResult, *, scenario: str | None = None, seed: int | None = None,
                start_config: Config | None = None) -> RecordSource:
    """A record of an offline run (``flexarm simulate``), laid out as a run directory would be.

    ``start_config`` is the configuration the run started with (``result.config`` is the one
    it ended with, after payload and parameter changes); without it the end's is recorded.
    """
    cols = result.columns
    n_rows = int(cols["t"].size)
    summary = json_safe(result.summary)
    meta = {
        "kind": "simulate", "status": "finished", "scenario": scenario, "mode": "offline",
        "backend": summary.get("backend"), "seed": summary.get("seed", seed),
        "sample_time": result.config.run.sample_time, "duration": result.config.run.duration,
        "columns": list(COLUMNS), "samples": n_rows,
    }

    def rows(chunk_rows: int) -> Iterator[np.ndarray]:
        for start in range(0, n_rows, chunk_rows):
            yield np.column_stack([cols[c][start:start + chunk_rows] for c in COLUMNS]).astype(np.float64)

    return RecordSource(metadata=meta, params=config_to_nested(start_config or result.config),
                        param_log=list(result.param_log), summary=summary, rows=rows, n_rows=n_rows)


def _start_config(params: dict[str, Any]) -> Config | None:
    try:
        return config_from_nested(params)
    except ParamError:
        return None  # a record from another version: coefficients are then left out


def _is_payload_duplicate(entry: dict[str, Any], events: list[dict[str, Any]]) -> bool:
    """A param-log entry that only repeats a ``payload_change`` event (the session logs both)."""
    changes = entry.get("changes") or {}
    if set(changes) != {"plant.tip_mass"}:
        return False
    return any(e.get("type") == "payload_change" and e.get("t") == entry.get("t")
               and e.get("tip_mass") == changes["plant.tip_mass"] for e in events)


def timeline(src: RecordSource) -> list[dict[str, Any]]:
    """All events of the run, by time: each a dict with ``t`` [s] and ``type``.

    Types: the controller's (``identification_start``, ``identification_failed``,
    ``omega0_update`` with ``controller`` = the coefficients after it, ``residual_mismatch``
    with the residual ``ratio``, ``payload_change``, ``emergency_stop``), ``param_change``
    (``changes``, ``reason``; from param_log.json) and ``run_end`` (``status``,
    ``fault_reason``). The first identification, which the controller starts without an
    event, gets an ``identification_start`` from the summary. Without a summary (a live
    or cut run) only the parameter changes and the run's end are known.
    """
    summary = src.summary or {}
    controller_events = [dict(e) for e in summary.get("events") or []]
    out = list(controller_events)
    idents = summary.get("identifications") or []
    if idents and not any(e.get("type") == "identification_start" and e.get("t") == idents[0]["t_start"]
                          for e in out):
        out.append({"t": idents[0]["t_start"], "type": "identification_start", "reason": idents[0]["reason"]})
    for entry in src.param_log:
        if not _is_payload_duplicate(entry, controller_events):
            out.append({"t": entry["t"], "type": "param_change", "changes": entry.get("changes", {}),
                        "reason": entry.get("reason")})
    # parameter changes act at the start of their sample, before that sample's retune (RunSession.step)
    out.sort(key=lambda e: (float(e["t"]), 0 if e["type"] in ("param_change", "payload_change") else 1))
    _add_coefficients(out, _start_config(src.params))
    if src.metadata.get("status"):
        t_end = float(summary["duration"]) if summary.get("duration") is not None else None
        out.append({"t": t_end if t_end is not None else (out[-1]["t"] if out else 0.0), "type": "run_end",
                    "status": src.metadata["status"], "fault_reason": src.metadata.get("fault_reason")})
    return out


def _add_coefficients(events: list[dict[str, Any]], config: Config | None) -> None:
    """Give each ``omega0_update`` the controller after it (replaying parameter changes like the session)."""
    if config is None:
        return
    plans = PlanCache()  # one outer-pole table per configuration the record went through
    for e in events:
        if e["type"] == "param_change":
            try:
                config = apply_overrides(config, e.get("changes") or {})
            except ParamError:
                continue
        elif e["type"] == "omega0_update":
            e["controller"] = transfer_functions_at(config, float(e["omega0"]), plans.table(config))


def identifications(src: RecordSource, events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The summary's identification windows, each with ``t_end`` [s] and ``ended_by``: its
    ``update``, its ``failure`` (an ``identification_failed`` event), the ``next`` window's
    start or the ``run_end``, whichever comes first."""
    windows = [dict(i) for i in (src.summary or {}).get("identifications") or []]
    run_end = max((float(e["t"]) for e in events if e["type"] == "run_end"), default=float("inf"))
    for k, w in enumerate(windows):
        t0 = float(w["t_start"])
        ends = [(run_end, "run_end")]
        if w.get("t_update") is not None:
            ends.append((float(w["t_update"]), "update"))
        ends += [(float(e["t"]), "failure") for e in events
                 if e["type"] == "identification_failed" and float(e["t"]) >= t0]
        if k + 1 < len(windows):
            ends.append((float(windows[k + 1]["t_start"]), "next"))
        w["t_end"], w["ended_by"] = min(ends, key=lambda end: end[0])
    return windows


def identifying_mask(t: np.ndarray, windows: list[dict[str, Any]]) -> np.ndarray:
    """1.0 where a sample lies in an identification window, [t_start, t_end) (up to and with
    the last sample for a window still open at the run's end), else 0.0."""
    mask = np.zeros(t.shape)
    for w in windows:
        start, stop = float(w["t_start"]), float(w["t_end"])
        inside = (t >= start) & ((t <= stop) if w["ended_by"] == "run_end" else (t < stop))
        mask[inside] = 1.0
    return mask

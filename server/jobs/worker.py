"""The process side of a job: one spawned process per job (entered through :mod:`server.jobs.guard`).

The process reports over a one-way pipe: ``("progress", done, extra)`` after each
run, then ``("result", body)`` or ``("error", message)``.
"""

from __future__ import annotations

import json
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_core import COLUMNS, Config, config_to_nested, simulate
from flexarm_core.batch.sweep import SWEEP_FIELDS, SweepPoint, run_sweep, summarize_sweep
from server.jsonsafe import json_safe
from server.records.store import RunStore, utc_now


def main(conn: Connection, job_id: str, kind: str, payload: dict[str, Any]) -> None:
    """Run the job and report its end (called by :func:`server.jobs.guard.main`)."""
    try:
        if kind == "experiments":
            result: Any = run_experiments(conn, job_id=job_id, **payload)
        else:
            result = run_sweep_job(conn, **payload)
    except Exception as exc:  # reported to the client as the job's error; the process ends either way
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    else:
        conn.send(("result", json.dumps(result, allow_nan=False)))  # text: cheap for the server to keep
    conn.close()


def run_experiments(conn: Connection, *, data_dir: str, job_id: str,
                    runs: list[tuple[str, Config, str | None, int]]) -> list[dict[str, Any]]:
    """Simulate each ``(run_id, config, scenario, seed)`` and record it; summaries in order.

    A record is written into the store's hidden staging directory and renamed into place
    only once complete, so a cancelled or killed job never leaves a half-written record
    in the list (the server removes what is staged)."""
    store = RunStore(Path(data_dir))
    out = []
    for done, (run_id, config, scenario, seed) in enumerate(runs, start=1):
        result = simulate(config, seed=seed)
        writer = store.create(run_id, publish=False, params=config_to_nested(config), metadata={
            "kind": "experiment", "status": "running", "scenario": scenario, "mode": "fast", "job": job_id,
            "backend": "simulated", "seed": seed, "sample_time": config.run.sample_time,
            "duration": config.run.duration, "columns": list(COLUMNS),
        })
        writer.append(np.column_stack([result.columns[c] for c in COLUMNS]))
        writer.write_json("param_log.json", result.param_log)
        writer.write_json("summary.json", result.summary)
        writer.update_metadata(status="finished", ended=utc_now(), samples=writer.rows_written)
        writer.close()
        store.publish(run_id)
        out.append(json_safe({"run_id": run_id, "scenario": scenario, "seed": seed, "summary": result.summary}))
        del result  # one run's columns in memory at a time
        conn.send(("progress", done, run_id))
    return out


def run_sweep_job(conn: Connection, *, points: list[SweepPoint], base: Config, rows: bool) -> dict[str, Any]:
    """The batch engine in this process (``workers=1``); ``{"fields", "rows", "summary"}``."""
    result = run_sweep(points, base=base, workers=1, progress=lambda done: conn.send(("progress", done, None)))
    out: dict[str, Any] = json_safe({"fields": list(SWEEP_FIELDS), "rows": result.rows() if rows else [],
                                     "summary": summarize_sweep(result)})
    return out

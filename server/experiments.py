"""Headless experiments (``POST /api/experiments``): fast runs in worker processes.

They never touch the real-time loop: each runs :func:`flexarm_core.simulate` in
a pool process at low CPU priority and is recorded like any run (kind ``experiment``).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_core import COLUMNS, Config, config_to_nested, simulate
from server.records.store import RunStore, new_run_id, utc_now


def _lower_priority() -> None:
    with contextlib.suppress(OSError):
        os.nice(10)  # the loop process runs SCHED_FIFO, but be polite to uvicorn too


def make_pool(workers: int) -> Executor:
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_lower_priority)


def run_experiment(data_dir: str, config: Config, *, scenario: str | None, seed: int) -> dict[str, Any]:
    """Simulate ``config`` with ``seed``, record it under ``data_dir``; return id and summary."""
    result = simulate(config, seed=seed)
    store = RunStore(Path(data_dir))
    run_id = new_run_id()
    writer = store.create(run_id, params=config_to_nested(config), metadata={
        "kind": "experiment", "status": "running", "scenario": scenario, "mode": "fast",
        "backend": "simulated", "seed": seed, "sample_time": config.run.sample_time,
        "duration": config.run.duration, "columns": list(COLUMNS),
    })
    writer.append(np.column_stack([result.columns[c] for c in COLUMNS]))
    writer.write_json("param_log.json", result.param_log)
    writer.write_json("summary.json", result.summary)
    writer.update_metadata(status="finished", ended=utc_now(), samples=writer.rows_written)
    writer.close()
    return {"run_id": run_id, "scenario": scenario, "seed": seed, "summary": result.summary}

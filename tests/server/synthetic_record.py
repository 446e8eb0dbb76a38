"""A finished-looking record written straight to disk, without a simulation: what the export
tests and ``bench/bench_exports.py`` measure long records on (an hour at 0.5 ms in seconds)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flexarm_core import COLUMNS, apply_overrides, scenario_config
from flexarm_core.config.params import config_to_nested


def write_synthetic_record(run_dir: Path, rows: int, *, sample_time: float = 5e-4, block: int = 100_000) -> None:
    """``rows`` samples of :data:`~flexarm_core.COLUMNS` into ``run_dir/samples.f64``, with the
    metadata, parameters and (empty) parameter log of a finished ``paper-exp1`` run.

    The time column is ``i * sample_time``; the other columns are standard-normal noise from seed 0,
    written ``block`` rows at a time, so the writer's memory stays bounded whatever ``rows`` is.
    """
    run_dir.mkdir(parents=True)
    config = apply_overrides(scenario_config("paper-exp1"), {"run.sample_time": sample_time})
    meta = {"id": run_dir.name, "kind": "live", "status": "finished", "scenario": "paper-exp1",
            "sample_time": sample_time, "columns": list(COLUMNS)}
    for name, obj in (("metadata.json", meta), ("params.json", config_to_nested(config)), ("param_log.json", [])):
        (run_dir / name).write_text(json.dumps(obj))
    rng = np.random.default_rng(0)
    with open(run_dir / "samples.f64", "wb") as fh:
        for start in range(0, rows, block):
            n = min(block, rows - start)
            data = rng.standard_normal((n, len(COLUMNS)))
            data[:, 0] = (start + np.arange(n)) * sample_time
            fh.write(data.astype("<f8").tobytes())

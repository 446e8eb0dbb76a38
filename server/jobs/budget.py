"""What a job may cost: a work budget (samples simulated) and a disk budget (bytes recorded).

Both are checked before a job is queued; a request over either is a 422 that names
the budget, its limit (and the setting that sets it) and the request's size.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from flexarm_core import COLUMNS, Config

#: the 422 item ``type`` of a request over a budget
BUDGET_EXCEEDED = "budget_exceeded"
#: bytes one recorded sample takes in ``samples.f64`` (a float64 per column)
SAMPLE_BYTES = 8 * len(COLUMNS)
#: runs one sweep request may ask for (POST /api/sweeps), whatever the budgets allow
MAX_RUNS = 20_000  # ~20 s on this 2-core machine (bench/RESULTS.md: ~1,000 runs/s)


class BudgetError(ValueError):
    """A request over a budget; ``detail`` is the 422 body's item."""

    def __init__(self, *, budget: str, setting: str, unit: str, limit: int, requested: int, how: str) -> None:
        self.detail: dict[str, Any] = {
            "loc": ["body"], "field": "body", "type": BUDGET_EXCEEDED, "budget": budget,
            "limit": limit, "requested": requested, "unit": unit,
            "msg": f"body: over the {budget} budget: the request needs {requested:,} {unit} ({how}); "
                   f"the limit is {limit:,} {unit} (FLEXARM_{setting.upper()})",
        }
        super().__init__(self.detail["msg"])


def run_samples(config: Config) -> int:
    """Samples one run of ``config`` computes (and records): duration / sample time, plus t = 0."""
    return round(config.run.duration / config.run.sample_time) + 1


def check_work(samples: int, *, limit: int, how: str) -> None:
    if samples > limit:
        raise BudgetError(budget="work", setting="job_max_samples", unit="samples", limit=limit,
                          requested=samples, how=how)


def check_experiments(configs: Iterable[Config], *, max_samples: int, max_disk_bytes: int) -> int:
    """Raise BudgetError if the experiments are over either budget; return their samples."""
    samples = sum(run_samples(c) for c in configs)
    check_work(samples, limit=max_samples, how="the sum over the experiments of duration / sample time")
    disk = samples * SAMPLE_BYTES
    if disk > max_disk_bytes:
        raise BudgetError(budget="disk", setting="job_max_disk_bytes", unit="bytes", limit=max_disk_bytes,
                          requested=disk, how=f"{samples:,} recorded samples x {SAMPLE_BYTES} bytes")
    return samples


def check_sweep(runs: int, base: Config, *, max_samples: int) -> int:
    """Raise BudgetError if ``runs`` runs of ``base``'s length are over the work budget (sweeps
    record nothing, so no disk budget); return their samples."""
    per_run = run_samples(base)
    samples = runs * per_run
    check_work(samples, limit=max_samples,
               how=f"{runs:,} runs x {per_run:,} samples (run.duration / run.sample_time of the current parameters)")
    return samples

"""Monte Carlo sweeps: many runs over true omega0, initial guess, noise, method and seed.

The points are a grid (:func:`grid_points`) or a random sample
(:func:`random_points`); :func:`run_sweep` runs them with the batch engine
(:mod:`flexarm_core.batch`) in chunks, on a local process pool by default or on
any :class:`concurrent.futures.Executor` (a dask.distributed
``Client.get_executor()``, say), and returns one row per run. Used by
``flexarm sweep`` and ``POST /api/experiments``.

Every run is the single run's method: the residual monitor with automatic re-identification and
the loss-of-control detector as ``base`` sets them (on by default), a payload change if ``base``
schedules one. A row is reproduced exactly by ``simulate(sweep_config(base, point), seed=point.seed)``
(tests/test_batch_parity.py).
"""

from __future__ import annotations

import itertools
import math
import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from flexarm_core.batch import RUN_FIELDS, BatchResult, run_batch
from flexarm_core.config.params import Config, ParamError, tip_mass_from_omega0
from flexarm_core.control.plan import PlanCache, RunPlan
from flexarm_core.identify import acceptance
from flexarm_core.run.configure import apply_overrides

#: about this many runs per task: the batch engine's per-sample cost is mostly per call, not per member
#: (10,000 runs on one worker: 7.2 s in chunks of 500, 3.9 s in chunks of 2,500); more only adds memory
MAX_CHUNK = 2500
EXECUTOR_CHUNK = 500  # runs per task on a caller's executor, whose size is not known here


class SweepPoint(NamedTuple):
    """One run: true omega0 [rad/s], initial guess [rad/s], noise scale (x base torque noise), method, seed."""

    omega0: float
    omega0_initial: float
    noise_scale: float
    method: str
    seed: int


SWEEP_FIELDS: tuple[str, ...] = ("index", "noise_scale", *RUN_FIELDS)  # the CSV columns, in order


def omega0_range(base: Config | None = None) -> tuple[float, float]:
    """The omega0 [rad/s] the tip-mass range of PARAM_SPECS allows for ``base``'s stiffness and length.

    :func:`~flexarm_core.identify.acceptance.omega0_range`, the one definition the estimator's plausible band is
    built on.
    """
    plant = (base or Config()).plant
    return acceptance.omega0_range(stiffness=plant.stiffness, length=plant.length)


def sweep_config(base: Config, point: SweepPoint) -> Config:
    """``base`` with the point's tip mass, initial guess, noise and method; raises ParamError on a bad value."""
    lo, hi = omega0_range(base)
    if not lo <= point.omega0 <= hi:
        raise ParamError("omega0", f"{point.omega0:g} rad/s is outside the allowed range [{lo:.3g}, {hi:.3g}] rad/s"
                         " (plant.tip_mass range)")  # fmt: skip
    if point.noise_scale < 0.0:
        raise ParamError("noise_scale", f"must be >= 0, got {point.noise_scale:g}")
    p = base.plant
    return apply_overrides(
        base,
        {
            "plant.tip_mass": tip_mass_from_omega0(point.omega0, stiffness=p.stiffness, length=p.length),
            "controller.omega0_initial": point.omega0_initial,
            "sensors.torque_noise_std": base.sensors.torque_noise_std * point.noise_scale,
            "estimator.method": point.method,
        },
    )


def sweep_configs(base: Config, points: Sequence[SweepPoint]) -> list[Config]:
    """:func:`sweep_config` of each point, built once per distinct point but its seed and shared by that point's
    runs (a Config is frozen: a value). 10,000 apply_overrides cost ~1 s before any run started, and a chunk
    pickles each distinct config once. Raises ParamError at the first bad point."""
    distinct: dict[tuple[object, ...], Config] = {}
    configs = []
    for p in points:
        key = p[:4]  # the point without its seed
        if key not in distinct:
            distinct[key] = sweep_config(base, p)
        configs.append(distinct[key])
    return configs


def grid_points(
    omega0: Iterable[float],
    omega0_initial: Iterable[float],
    noise_scale: Iterable[float],
    methods: Iterable[str],
    seeds: Iterable[int],
) -> list[SweepPoint]:
    """The Cartesian product of the axes."""
    return [
        SweepPoint(float(w), float(w0), float(s), str(m), int(seed))
        for w, w0, s, m, seed in itertools.product(omega0, omega0_initial, noise_scale, methods, seeds)
    ]


def random_points(
    count: int,
    *,
    omega0: tuple[float, float],
    omega0_initial: tuple[float, float],
    noise_scale: tuple[float, float],
    methods: Sequence[str],
    rng_seed: int = 0,
    first_seed: int = 0,
) -> list[SweepPoint]:
    """``count`` points, each range sampled uniformly ([lo, hi]), methods in turn; run i gets seed first_seed + i."""
    for name, (lo, hi) in (("omega0", omega0), ("omega0_initial", omega0_initial), ("noise_scale", noise_scale)):
        if lo > hi:
            raise ParamError(name, f"range low {lo:g} is above high {hi:g}")
    rng = np.random.default_rng(rng_seed)
    w = rng.uniform(*omega0, size=count)
    w0 = rng.uniform(*omega0_initial, size=count)
    s = rng.uniform(*noise_scale, size=count)
    return [
        SweepPoint(float(w[i]), float(w0[i]), float(s[i]), methods[i % len(methods)], first_seed + i)
        for i in range(count)
    ]


@dataclass
class SweepResult:
    """``points[i]`` gave ``batch.runs[field][i]``."""

    points: list[SweepPoint]
    batch: BatchResult

    def rows(self) -> list[dict[str, object]]:
        """One dict per run with :data:`SWEEP_FIELDS` (None for NaN)."""
        return [
            {"index": i, "noise_scale": p.noise_scale, **row}
            for i, (p, row) in enumerate(zip(self.points, self.batch.rows(), strict=True))
        ]


def task_size(runs: int, workers: int) -> int:
    """Runs per task: a worker's share of ``runs`` in equal tasks of about :data:`MAX_CHUNK` (10,008 runs on 2
    workers: 4 of 2,502, not 4 of 2,500 and one of 8 that a worker runs alone at the end for a task's fixed
    cost, ~0.25 s)."""
    share = math.ceil(runs / workers)
    return max(1, math.ceil(share / max(1, round(share / MAX_CHUNK))))


def _run_chunk(configs: list[Config], seeds: list[int], plans: list[RunPlan]) -> BatchResult:
    return run_batch(configs, seeds, plans=plans)


def run_sweep(
    points: Sequence[SweepPoint],
    *,
    base: Config | None = None,
    executor: Executor | None = None,
    workers: int | None = None,
    chunk_size: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> SweepResult:
    """Run every point (see the module docstring) and return the rows in the order of ``points``.

    Parameters
    ----------
    points : the runs (:func:`grid_points`, :func:`random_points`).
    base : the config the points modify (default ``Config()``: the paper's arm, 2 s run).
    executor : where chunks run; default a spawn process pool of ``workers`` (default: CPU count);
        ``workers=1`` without an executor runs in this process.
    chunk_size : runs per task; default a worker's share of the runs in equal tasks of about MAX_CHUNK
        (EXECUTOR_CHUNK on a caller's executor).
    progress : called with the number of runs finished so far after each chunk.

    Raises ParamError (before anything runs) if a point is out of range.
    """
    base = base or Config()
    configs = sweep_configs(base, points)
    # each distinct configuration's plan (its outer-pole table: 60-140 ms), prepared here once and shipped
    # with the chunks, not rebuilt by every chunk in every worker
    cache = PlanCache()
    plans = [cache.plan(c) for c in configs]
    # Chunks of one method and neighbouring omega0 share plant tables; results go back to the caller's order.
    order = sorted(range(len(points)), key=lambda i: (points[i].method, points[i].omega0))
    n_workers = workers or os.cpu_count() or 1
    # a caller's executor (a dask cluster) may have any number of workers: many tasks, as before
    size = chunk_size or (EXECUTOR_CHUNK if executor is not None else task_size(len(order), n_workers))
    chunks = [order[i : i + size] for i in range(0, len(order), size)]
    parts: dict[int, BatchResult] = {}
    done = 0

    def finished(ci: int, part: BatchResult) -> None:
        nonlocal done
        parts[ci] = part
        done += len(part)
        if progress is not None:
            progress(done)

    def args(chunk: list[int]) -> tuple[list[Config], list[int], list[RunPlan]]:
        return [configs[i] for i in chunk], [points[i].seed for i in chunk], [plans[i] for i in chunk]

    if executor is None and (n_workers == 1 or len(chunks) <= 1):
        for ci, chunk in enumerate(chunks):
            finished(ci, _run_chunk(*args(chunk)))
    else:
        own = executor is None
        pool = executor or ProcessPoolExecutor(max_workers=n_workers, mp_context=mp.get_context("spawn"))
        try:
            futures: dict[Future[BatchResult], int] = {
                pool.submit(_run_chunk, *args(c)): ci for ci, c in enumerate(chunks)
            }
            for fut in as_completed(futures):
                finished(futures[fut], fut.result())
        finally:
            if own:
                pool.shutdown(cancel_futures=True)
    return SweepResult(list(points), _merge([parts[ci] for ci in range(len(chunks))], chunks, len(points)))


def _merge(parts: list[BatchResult], chunks: list[list[int]], n: int) -> BatchResult:
    runs: dict[str, np.ndarray] = {}
    idents: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    events: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    for part, chunk in zip(parts, chunks, strict=True):
        for k, v in part.runs.items():
            if k not in runs:
                runs[k] = np.empty(n, dtype=v.dtype if v.dtype.kind != "U" else object)
            runs[k][chunk] = v
        for j, i in enumerate(chunk):
            if part.identifications:
                idents[i], events[i] = part.identifications[j], part.events[j]
    for k in ("method", "status"):
        if k in runs:
            runs[k] = runs[k].astype(str)
    return BatchResult(runs, identifications=idents, events=events)


def summarize_sweep(result: SweepResult, *, by: Sequence[str] = ("method", "noise_scale")) -> list[dict[str, Any]]:
    """Figures per group of runs (keys of SweepPoint in ``by``).

    ``t1_median``/``t1_p95`` [s]: time until the estimate stays within 1%, a run that
    never gets there counting as infinite; ``err_median``: median |relative error|
    of the frozen estimate; ``false_settle``: fraction settled but later > 2% off;
    ``failed``: fraction with no estimate by Delta; ``rms_after``: median RMS tip
    error after the update [rad].
    """
    r = result.batch.runs
    keys = [tuple(getattr(p, k) for k in by) for p in result.points]
    out = []
    for key in sorted(set(keys)):
        sel = np.array([k == key for k in keys])
        t1 = np.where(np.isnan(r["t_within_1pct"][sel]), np.inf, r["t_within_1pct"][sel])
        # inverted_cdf picks a sample, never interpolates: safe with the infinite (never within 1%) runs.
        err = np.abs(r["rel_error"][sel])
        rms = r["rms_tip_error_after_update"][sel]
        out.append({
            **dict(zip(by, key, strict=True)),
            "runs": int(sel.sum()),
            "t1_median": float(np.quantile(t1, 0.5, method="inverted_cdf")),
            "t1_p95": float(np.quantile(t1, 0.95, method="inverted_cdf")),
            "err_median": float(np.nanmedian(err)) if np.isfinite(err).any() else math.nan,
            "false_settle": float(np.mean(r["false_settle"][sel])),
            "failed": float(np.mean(r["status"][sel] == "failed")),
            "rms_after": float(np.nanmedian(rms)) if np.isfinite(rms).any() else math.nan,
        })  # fmt: skip
    return out

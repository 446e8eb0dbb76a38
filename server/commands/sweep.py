"""``flexarm sweep``: Monte Carlo over true omega0, initial guess, noise, estimator method and seed.

Runs the batch engine (flexarm_core.batch.sweep.run_sweep) on a local process pool,
or with ``--engine dask`` on a dask.distributed cluster (an existing scheduler
with ``--dask-address``, else a LocalCluster on 127.0.0.1). Writes one CSV row
per run, prints a summary table, and with ``--plot`` draws the figures (Agg).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flexarm_core.config.overrides import parse_set

if TYPE_CHECKING:
    from concurrent.futures import Executor


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    parser = subparsers.add_parser(
        "sweep",
        help="Monte Carlo runs over omega0, initial guess, noise, method and seed (batch engine)",
        description="Run many simulated experiments at once. A VALUES argument is a list 'a,b,c' or a range "
        "'lo:hi:n' (n points, linearly spaced); with --random N each range 'lo:hi' is sampled uniformly.",
    )
    parser.add_argument("--omega0", default="8:30:12", metavar="VALUES",
                        help="true natural frequency in rad/s, set through the tip mass (default 8:30:12)")
    parser.add_argument("--omega0-initial", default="9", metavar="VALUES",
                        help="controller's initial guess in rad/s (default 9, the paper's)")
    parser.add_argument("--noise", default="1", metavar="VALUES",
                        help="strain-gauge noise as a multiple of sensors.torque_noise_std (default 1)")
    parser.add_argument("--method", default="algebraic,svf-ls", help="estimator methods, comma-separated")
    parser.add_argument("--seeds", type=int, default=10, help="seeds per grid point (default 10)")
    parser.add_argument("--first-seed", type=int, default=0, help="first sensor-noise seed (default 0)")
    parser.add_argument("--random", type=int, default=None, metavar="N",
                        help="sample N random points from the ranges instead of the grid")
    parser.add_argument("--sample-seed", type=int, default=0, help="seed of the --random sampling (default 0)")
    parser.add_argument("--scenario", default=None, help="base config from this scenario (default: defaults)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="parameter override of the base config, e.g. estimator.delta=0.3 (repeatable)")
    parser.add_argument("--out", type=Path, default=Path("sweep.csv"), help="CSV file (default sweep.csv)")
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG", help="also draw the figures to PNG")
    parser.add_argument("--workers", type=int, default=None, help="processes / dask workers (default: CPUs)")
    parser.add_argument("--chunk-size", type=int, default=None,
                        help="runs per task (default: a worker's share in tasks of about 2500; 500 on dask)")
    parser.add_argument("--engine", choices=("local", "dask"), default="local",
                        help="local process pool (default) or a dask.distributed cluster")
    parser.add_argument("--dask-address", default=None,
                        help="scheduler address for --engine dask (default: start a LocalCluster on 127.0.0.1)")
    parser.add_argument("--dask-threads", action="store_true",
                        help="LocalCluster with threads in this process instead of worker processes")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


class UsageError(ValueError):
    pass


def require_dask() -> None:
    """UsageError naming the extra to install when dask.distributed cannot be imported."""
    try:
        import distributed  # noqa: F401
    except ImportError as exc:
        raise UsageError(
            f"--engine dask needs dask.distributed, which is not installed ({exc}): install the dask extra,"
            " pip install -e '.[dask]' in the source tree (or pip install 'dask[distributed]'),"
            " or use --engine local"
        ) from None


def parse_values(text: str, *, name: str, sample: bool) -> list[float] | tuple[float, float]:
    """'a,b,c' -> [a, b, c]; 'lo:hi:n' -> n points; with ``sample``, 'lo:hi' -> (lo, hi) and 'a' -> (a, a)."""
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) not in (2, 3) or any(not math.isfinite(p) for p in parts):
                raise ValueError
            lo, hi = parts[0], parts[1]
            if lo > hi:
                raise UsageError(f"--{name}: range low {lo:g} is above high {hi:g}")
            if sample:
                return lo, hi
            n = int(parts[2]) if len(parts) == 3 else 2
            if n < 1 or (len(parts) == 3 and parts[2] != n):
                raise UsageError(f"--{name}: the number of points must be a whole number >= 1, got {parts[2]:g}")
            return [lo + (hi - lo) * i / (n - 1) for i in range(n)] if n > 1 else [lo]
        values = [float(p) for p in text.split(",") if p.strip()]
        if not values or any(not math.isfinite(v) for v in values):
            raise ValueError
    except UsageError:
        raise
    except ValueError:
        raise UsageError(f"--{name}: expected 'a,b,c' or 'lo:hi[:n]' with finite numbers, got {text!r}") from None
    if sample:
        if len(values) != 1:
            raise UsageError(f"--{name}: with --random give a range 'lo:hi' or one value, got {text!r}")
        return values[0], values[0]
    return values


#: where a LocalCluster's scheduler serves HTTP: loopback, a port the system picks
LOOPBACK_ANY_PORT = "127.0.0.1:0"


@contextlib.contextmanager
def dask_executor(address: str | None, *, workers: int, threads: bool) -> Iterator[Executor]:
    """A concurrent.futures Executor on a dask.distributed cluster (LocalCluster on 127.0.0.1 unless ``address``)."""
    from distributed import Client, LocalCluster

    if address:
        with Client(address) as client:
            yield client.get_executor()
        return
    with (
        # tcp on 127.0.0.1 also for the threaded cluster (whose default transport is in-process); the
        # scheduler's HTTP server on a free port there (None still binds its default, 8787)
        LocalCluster(n_workers=workers, threads_per_worker=1, processes=not threads, protocol="tcp://",
                     host="127.0.0.1", dashboard_address=LOOPBACK_ANY_PORT) as cluster,  # fmt: skip
        Client(cluster) as client,
    ):
        yield client.get_executor()


def run(args: argparse.Namespace) -> int:
    # One BLAS thread per worker process: the plant tables' 5x5 expm is ~10x slower with OpenBLAS
    # threads fighting over 2 shared cores. Inherited by the spawned workers; the user's value wins.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from flexarm_core import Config, ParamError, apply_overrides, scenario_config
    from flexarm_core.batch.sweep import (
        SWEEP_FIELDS,
        grid_points,
        random_points,
        run_sweep,
        summarize_sweep,
        sweep_configs,
    )
    from flexarm_core.config.params import PARAM_SPECS

    try:
        base = scenario_config(args.scenario) if args.scenario else Config()
        base = apply_overrides(base, dict(_pair(item) for item in args.overrides))
        methods = [m.strip() for m in args.method.split(",") if m.strip()]
        known = PARAM_SPECS["estimator.method"].choices
        bad = [m for m in methods if m not in known]
        if bad or not methods:
            raise UsageError(f"--method: unknown {', '.join(bad) or '(none)'}; known: {', '.join(known)}")
        sample = args.random is not None
        axes: dict[str, Any] = {name: parse_values(getattr(args, attr), name=name, sample=sample)
                for name, attr in (("omega0", "omega0"), ("omega0-initial", "omega0_initial"), ("noise", "noise"))}
        if sample:
            if args.random < 1:
                raise UsageError(f"--random: need at least 1 run, got {args.random}")
            points = random_points(args.random, omega0=axes["omega0"], omega0_initial=axes["omega0-initial"],
                                   noise_scale=axes["noise"], methods=methods,
                                   rng_seed=args.sample_seed, first_seed=args.first_seed)
        else:
            if args.seeds < 1:
                raise UsageError(f"--seeds: need at least 1, got {args.seeds}")
            points = grid_points(axes["omega0"], axes["omega0-initial"], axes["noise"], methods,
                                 range(args.first_seed, args.first_seed + args.seeds))
        workers = args.workers or os.cpu_count() or 1
        if workers < 1:
            raise UsageError(f"--workers: need at least 1, got {workers}")
        kwargs: dict[str, Any] = {"base": base, "workers": workers}
        if args.chunk_size is not None:
            if args.chunk_size < 1:
                raise UsageError(f"--chunk-size: need at least 1, got {args.chunk_size}")
            kwargs["chunk_size"] = args.chunk_size
        sweep_configs(base, points)  # validate every point before anything runs
        if args.engine == "dask":
            require_dask()
    except (ParamError, UsageError, KeyError) as exc:
        print(f"flexarm sweep: {exc}", file=sys.stderr)
        return 2

    from tqdm import tqdm

    with tqdm(total=len(points), unit="run", file=sys.stderr, disable=args.no_progress) as bar:
        def progress(done: int) -> None:
            bar.update(done - bar.n)

        if args.engine == "dask":
            with dask_executor(args.dask_address, workers=workers, threads=args.dask_threads) as executor:
                result = run_sweep(points, executor=executor, progress=progress, **kwargs)
        else:
            result = run_sweep(points, progress=progress, **kwargs)

    rows = result.rows()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(SWEEP_FIELDS))
        writer.writeheader()
        writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in rows)
    print(f"flexarm sweep: {len(rows)} runs -> {args.out}")
    print(format_summary(summarize_sweep(result)))
    if args.plot is not None:
        plot_sweep(result, args.plot)
        print(f"flexarm sweep: figures -> {args.plot}")
    return 0


def _pair(item: str) -> tuple[str, str]:
    try:
        return parse_set(item)
    except ValueError as exc:
        raise UsageError(f"--set: {exc}") from None


def format_summary(groups: list[dict[str, Any]]) -> str:
    """The summary as a markdown table (times in s, errors as %)."""
    head = ("| method | noise x | runs | t to 1% median | t to 1% p95 | median abs error | false settled | failed"
            " | RMS tip error after update |")  # fmt: skip
    lines = [head, "|" + " --- |" * 9]
    for g in groups:
        lines.append(
            f"| {g['method']} | {g['noise_scale']:g} | {g['runs']} | {_s(g['t1_median'])} | {_s(g['t1_p95'])} | "
            f"{g['err_median']:.3%} | {g['false_settle']:.1%} | {g['failed']:.1%} | {g['rms_after'] * 1e3:.2f} mrad |"
        )
    return "\n".join(lines)


def _s(t: float) -> str:
    return "never" if math.isinf(t) else f"{t:.3f}"


def plot_sweep(result: Any, path: Path) -> None:
    """Frozen-estimate error and time to 1% against true omega0, per method (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = result.batch.runs
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for method in dict.fromkeys(r["method"].tolist()):
        sel = r["method"] == method
        ax1.scatter(r["omega0_true"][sel], 100 * r["rel_error"][sel], s=6, alpha=0.5, label=method)
        ax2.scatter(r["omega0_true"][sel], r["t_within_1pct"][sel], s=6, alpha=0.5, label=method)
    ax1.axhline(0.0, color="k", lw=0.5)
    ax1.set(xlabel="true omega0 [rad/s]", ylabel="error of the frozen estimate [%]")
    ax2.set(xlabel="true omega0 [rad/s]", ylabel="time until within 1% [s]", ylim=(0, None))
    for ax in (ax1, ax2):
        ax.legend()
        ax.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)

"""Benchmark report: identification, tracking and speed, algebraic estimator against the alternatives.

    python bench/report.py --out bench/RESULTS.md          # full (about a minute on 2 cores)
    python bench/report.py --quick --out /tmp/RESULTS.md   # a fast, smaller version

Identification and tracking are Monte Carlo with the batch engine
(flexarm_core.batch.sweep.run_sweep); speed compares the core's single run and the
batch engine with the same closed loop whose plant is integrated by scipy's
solve_ivp (bench/ivp_arm.py), measured in the same run. Prints the markdown and
writes it to --out with the command and the machine.
"""

from __future__ import annotations

import os

# One BLAS thread per process (set before numpy loads; the pool's workers inherit it): the plant
# tables' 5x5 expm is ~10x slower when OpenBLAS threads compete for 2 shared cores.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import platform
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ivp_arm import IvpArm
from sections import replace_section, write_text_whole

from flexarm_core import Config, RunSession, apply_overrides, scenario_config
from flexarm_core.batch.sweep import SweepResult, grid_points, random_points, run_sweep
from flexarm_core.config.scenarios import PAPER_SCHEDULE
from flexarm_core.run.known_shadow import result_with_shadow

METHODS = ("algebraic", "svf-ls")
NOISE = (1.0, 2.0, 5.0)
BANDS = ((8.0, 15.0), (15.0, 22.0), (22.0, 30.0))  # rad/s, the omega0 range in three bands
LONG_DELTA = 0.5  # s: Delta, the paper's freeze time (the default)


def paper_schedule() -> Config:
    """The defaults on the paper's schedule: the identification runs on the first move, from rest at t = 0,
    in a 2 s run, on the nominal reference (no re-plan, no provisional retune: the estimators compared on the
    same excitation; bench_first_move measures what the defaults' re-plan buys)."""
    nominal = {"controller.replan": False, "controller.provisional_start": 0.0}
    return apply_overrides(Config(), {**PAPER_SCHEDULE, **nominal})


def _q(x: np.ndarray, p: float) -> float:
    """Quantile that never interpolates (runs never within 1% count as infinite)."""
    return float(np.quantile(x, p, method="inverted_cdf")) if x.size else float("nan")


def _t(x: float) -> str:
    return f"> {LONG_DELTA:g}" if not np.isfinite(x) else f"{x:.3f}"


def identification(seeds: int, omega0: list[float], workers: int) -> tuple[list[str], dict[str, float]]:
    base = paper_schedule()
    at_delta = run_sweep(grid_points(omega0, [9.0], NOISE, METHODS, range(seeds)), base=base, workers=workers)
    # Measured within the identification as configured (Delta = 0.5 s): left running longer, the algebraic
    # quotient spikes where d_f crosses zero late in the window (METHOD-NOTES), which the freeze exists to avoid.
    long = at_delta
    lines = [
        f"Initial guess 9 rad/s, true omega0 on {len(omega0)} points from {omega0[0]:g} to {omega0[-1]:g} rad/s,"
        f" {seeds} seeds each ({len(omega0) * seeds} runs per row). Time to 1%: from the start until the running"
        f" estimate stays within 1% up to the freeze at Delta = {LONG_DELTA:g} s ('> {LONG_DELTA:g}' = not within"
        f" 1% at Delta). The defaults on the paper's schedule (identification on the first move, from rest at"
        f" t = 0; flexarm_core.config.scenarios.PAPER_SCHEDULE), so with the acceptance's checks and its settle"
        f" extension past Delta. Error: of the estimate the acceptance passed (frozen), over the runs it passed."
        f" False settled: the settle rule (spread < 0.2% over 50 ms) fired, but the estimate later left 2% before"
        f" the window ended. Refused: the first identification ended failed (not settled, or the window's"
        f" least-squares fit disagreed by more than estimator.fit_tolerance), so the omega0 in use stayed.",
        "",
        "| method | noise | omega0 band [rad/s] | runs | time to 1%: median [s] | p95 [s] | |error| accepted: median"
        " | p95 | false settled | refused |",
        "|" + " --- |" * 10,
    ]
    figures: dict[str, float] = {}
    for method in METHODS:
        for noise in NOISE:
            for band in (None, *BANDS):
                sel_d = _select(at_delta, method, noise, band)
                sel_l = _select(long, method, noise, band)
                t1 = long.batch.runs["t_within_1pct"][sel_l]
                t1 = np.where(np.isnan(t1), np.inf, t1)
                err = np.abs(at_delta.batch.runs["rel_error"][sel_d])
                err = err[~np.isnan(err)]  # the accepted ones: a refused run has no estimate (its own column)
                false = float(np.mean(long.batch.runs["false_settle"][sel_l]))
                failed = float(np.mean(at_delta.batch.runs["status"][sel_d] == "failed"))
                name = "all" if band is None else f"{band[0]:g}-{band[1]:g}"
                if band is None:
                    figures[f"{method}/{noise:g}/t1_median"] = _q(t1, 0.5)
                    figures[f"{method}/{noise:g}/t1_p95"] = _q(t1, 0.95)
                    figures[f"{method}/{noise:g}/err_median"] = _q(err, 0.5)
                lines.append(
                    f"| {method} | {noise:g}x | {name} | {int(sel_l.sum())} | {_t(_q(t1, 0.5))} | {_t(_q(t1, 0.95))}"
                    f" | {_q(err, 0.5):.3%} | {_q(err, 0.95):.3%} | {false:.1%} | {failed:.1%} |"
                )
    return lines, figures


def _select(result: SweepResult, method: str, noise: float, band: tuple[float, float] | None) -> np.ndarray:
    r = result.batch.runs
    sel = (r["method"] == method) & np.isclose([p.noise_scale for p in result.points], noise)
    if band is not None:
        sel &= (r["omega0_true"] >= band[0]) & (r["omega0_true"] <= band[1])
    return sel


def tracking(seeds: int, omega0: list[float], workers: int) -> list[str]:
    base = paper_schedule()
    adaptive = run_sweep(grid_points(omega0, [9.0], [1.0], METHODS, range(seeds)), base=base, workers=workers)
    fixed_base = apply_overrides(base, {"controller.adapt": False})
    fixed = run_sweep(grid_points(omega0, [9.0], [1.0], ["algebraic"], range(seeds)), base=fixed_base,
                      workers=workers)  # fmt: skip
    lines = [
        "Default noise, initial guess 9 rad/s, 1 rad rest-to-rest move in 1 s, 2 s runs. Tip error = true tip"
        " minus reference over t >= 0.5 s (after the update; the same window for the fixed-omega0 loop, which"
        " keeps 9 rad/s). Medians over the runs of a band. The max is reached at t = 0.5 s itself, from the error"
        " built up under the wrong omega0 before the update, so it is the same for all three loops.",
        "",
        "| loop | omega0 band [rad/s] | runs | RMS tip error [mrad] | max tip error [mrad] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for label, result, method in (
        ("adaptive, algebraic", adaptive, "algebraic"),
        ("adaptive, svf-ls", adaptive, "svf-ls"),
        ("fixed omega0 = 9", fixed, "algebraic"),
    ):
        for band in BANDS:
            sel = _select(result, method, 1.0, band)
            r = result.batch.runs
            rms = 1e3 * r["rms_tip_error_after_freeze"][sel]
            mx = 1e3 * r["max_abs_tip_error_after_freeze"][sel]
            lines.append(f"| {label} | {band[0]:g}-{band[1]:g} | {int(sel.sum())} | {np.median(rms):.2f} |"
                         f" {np.median(mx):.2f} |")  # fmt: skip
    return lines


def _single(config: Config, seed: int, *, ivp: bool) -> tuple[float, float]:
    """Wall time of one run's closed loop, and of its result (summary; the core's run adds the known-omega0
    shadow run, which a run on another backend skips: so the loops are what is compared)."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    session = RunSession(config, backend=IvpArm(config, rng), seed=seed) if ivp else RunSession(config, seed=seed)
    for _ in range(round(config.run.duration / config.run.sample_time)):
        session.step()
    t1 = time.perf_counter()
    result_with_shadow(session)  # as session.result() on the solve_ivp backend
    return t1 - t0, time.perf_counter() - t1


def speed(batch_runs: int, repeats: int, workers: int) -> tuple[list[str], dict[str, float]]:
    # The method the sweeps run (residual monitor, re-identification and loss-of-control detector on), so
    # the batch and the single run are compared on the same work.
    config = scenario_config("paper-exp1")
    duration = config.run.duration
    _single(config, 0, ivp=False)  # warm-up: imports, first expm
    cores = [_single(config, s, ivp=False) for s in range(repeats)]
    core, result = statistics.median(c[0] for c in cores), statistics.median(c[1] for c in cores)
    ivp = statistics.median(_single(config, s, ivp=True)[0] for s in range(max(2, repeats // 5)))
    base = paper_schedule()
    w = list(np.linspace(8.0, 30.0, 12))
    grid = grid_points(w, [9.0], [1.0], ["algebraic"], range(-(-batch_runs // len(w))))[:batch_runs]
    t0 = time.perf_counter()
    run_sweep(grid[: min(1000, batch_runs)], base=base, workers=1)
    one_proc = min(1000, batch_runs) / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    run_sweep(grid, base=base, workers=workers)
    t_grid = time.perf_counter() - t0
    rand = random_points(batch_runs, omega0=(8.0, 30.0), omega0_initial=(9.0, 9.0), noise_scale=(1.0, 1.0),
                         methods=["algebraic"])  # fmt: skip
    t0 = time.perf_counter()
    run_sweep(rand, base=base, workers=workers)
    t_rand = time.perf_counter() - t0
    lines = [
        f"paper-exp1 ({duration:g} s at Ts = 2 ms). solve_ivp: the same RunSession with the plant integrated by"
        " scipy's solve_ivp (RK45, rtol 1e-9, friction events; bench/ivp_arm.py), controller as a ZOH per sample."
        " A single run's wall time is its closed loop; its result (the summary, with the known-omega0 shadow"
        " run of run.known_shadow_max) is timed apart. The batch computes its per-run figures itself (no shadow run).",
        "",
        "| figure | value | against solve_ivp (ratio) |",
        "| --- | --- | --- |",
        f"| single run, core: wall time (median of {repeats}) | {core * 1e3:.1f} ms | {ivp / core:.0f}x faster |",
        f"| single run, core: real-time factor | {duration / core:.0f}x | {duration / ivp:.2f}x for solve_ivp |",
        f"| single run, solve_ivp: wall time | {ivp * 1e3:.0f} ms | 1 |",
        f"| single run, core: its result (summary and known-omega0 shadow) | {result * 1e3:.1f} ms | |",
        f"| batch, 1 process: runs per second | {one_proc:.0f} | {one_proc * ivp:.0f}x |",
        f"| batch, {workers} processes, {batch_runs} runs, 12 distinct omega0: wall time | {t_grid:.2f} s"
        f" ({batch_runs / t_grid:.0f} runs/s) | {batch_runs / t_grid * ivp:.0f}x |",
        f"| batch, {workers} processes, {batch_runs} runs, all omega0 distinct: wall time | {t_rand:.2f} s"
        f" ({batch_runs / t_rand:.0f} runs/s) | {batch_runs / t_rand * ivp:.0f}x |",
        f"| batch vs core single runs, {workers} processes, 12 distinct omega0 | | {batch_runs / t_grid * core:.0f}x"
        " the single-run rate (1 process) |",
    ]
    return lines, {"t_grid": t_grid, "t_rand": t_rand}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench/RESULTS.md"))
    ap.add_argument("--quick", action="store_true", help="fewer seeds and runs (for a smoke test)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    quick = args.quick
    omega0 = list(np.linspace(8.0, 30.0, 12))
    seeds = 3 if quick else 20  # 12 x 20 = 240 runs per (method, noise): the issue asks >= 200
    t_start = time.perf_counter()
    ident, fig = identification(seeds, omega0, args.workers)
    track = tracking(2 if quick else 10, omega0, args.workers)
    spd, _ = speed(1000 if quick else 10_000, 5 if quick else 15, args.workers)
    alg, svf = fig["algebraic/1/t1_median"], fig["svf-ls/1/t1_median"]
    goal = [
        f"- Algebraic at least as fast to 1% as the baseline at the paper's noise (median): {alg:.3f} s vs"
        f" {svf:.3f} s: **{'met' if alg <= svf else 'not met'}**.",
        f"- Algebraic median time to 1% under 0.3 s at the paper's noise: {alg:.3f} s:"
        f" **{'met' if alg < 0.3 else 'not met'}**.",
    ]
    try:
        import scipy

        scipy_version = scipy.__version__
    except ImportError:  # pragma: no cover
        scipy_version = "?"
    cmd = "python bench/report.py" + (" --quick" if quick else "") + f" --out {args.out}"
    text = "\n".join([
        "# Benchmark report" + (" (quick)" if quick else ""),
        "",
        f"Command: `{cmd}` ({time.perf_counter() - t_start:.0f} s).",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}),"
        f" Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy_version},"
        f" OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, {args.workers} worker processes.",
        "",
        "## Goal", "", *goal, "",
        "## Identification", "", *ident, "",
        "## Tracking", "", *track, "",
        "## Speed", "", *spd, "",
    ])  # fmt: skip
    print(text)
    write_report(args.out, text)


# The report's own block of bench/RESULTS.md; the rest of the file (other benches' marked sections and the
# prose and tables written by hand around them) is theirs and stays as it is.
BEGIN, END = "<!-- report:begin -->", "<!-- report:end -->"
# Any bench's block marker: a file from before the report had its own markers ends its part at the first one.
MARKER = re.compile(r"^<!-- [\w.-]+:begin -->$", re.MULTILINE)


def write_report(path: Path, text: str) -> None:
    """Replace the report's block of ``path`` with ``text``; everything else in the file stays.

    A file written before the block had markers starts with the report, unmarked, up to the first
    other marker: that part is replaced and the rest kept."""
    old = path.read_text() if path.exists() else ""
    if BEGIN not in old and old.startswith("# Benchmark report"):
        first = MARKER.search(old)
        old = old[first.start():] if first else ""
    if BEGIN not in old:
        old = f"{BEGIN}\n{END}\n" + ("\n" + old if old else "")
    write_text_whole(path, replace_section(old, text.strip("\n"), begin=BEGIN, end=END))


if __name__ == "__main__":
    main()

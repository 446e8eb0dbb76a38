"""Can a retune be trusted? Identification, re-identification and retune figures over the whole payload range.

    python bench/bench_trust.py --out bench/RESULTS.md   # 200 runs per cell, 16 cells (~20 min on 2 loaded cores)
    python bench/bench_trust.py --quick                  # 16 runs per cell, prints only
    python bench/bench_trust.py --cells algebraic:1:no --runs 200 --failures   # one cell, its failing runs listed
    python bench/bench_trust.py --cells algebraic:2:yes --engine batch      # the same figures, batch engine (faster)

Each cell is (method, noise, payload change
or not) and holds ``--runs`` 10 s runs: run i has seed i and a tip mass on a log grid
over the WHOLE allowed range of ``plant.tip_mass`` (omega0 80 down to 2.5 rad/s), with
the payload-change scenario's four moves, the initial guess 9 rad/s and automatic
re-identification on. With a payload change the mass doubles at the scenario's 3.7 s (halves where
doubling leaves the range). Runs are single-run :func:`flexarm_core.simulate` in a
process pool (the batch engine now gives the same runs; single runs keep this bench
independent of it).

Every figure is read from the run's summary and events (``identifications``,
``omega0_update`` events, ``omega0_final``, ``loss_of_control``) and its columns, never
from private state, so the table measures whatever acceptance and retune rules the
core has; the truth is computed here from the config.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread per worker on 2 shared cores

import argparse
import dataclasses
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sections  # bench/, this script's directory
from trust_runs import (  # bench/, this script's directory
    CHANGE_TIME,
    DURATION,
    METHODS,
    NOISE,
    OFF,
    Cell,
    batch_runs,
    config_of,
    one_run,
    tip_masses,
    truth_of,
)

from flexarm_core import Config, apply_overrides, omega0_from_tip_mass, simulate
from flexarm_core.config.overrides import parse_sets

BEGIN, END = "<!-- bench_trust:begin -->", "<!-- bench_trust:end -->"


def _task(args: tuple[Cell, int, int]) -> tuple[Cell, dict[str, Any]]:
    cell, i, n = args
    return cell, one_run(cell, i, n)


def checked_sets(items: list[str]) -> dict[str, str]:
    """``--set KEY=VALUE`` items as overrides, checked now (a bad key or value: its error here, not per run)."""
    try:
        sets = parse_sets(items)
        apply_overrides(Config(), sets)
    except ValueError as exc:
        raise SystemExit(f"--set: {exc}") from None
    return sets


def parse_cells(text: str) -> list[Cell]:
    """``method:noise:yes|no`` items, comma-separated (``algebraic:1:no,svf-ls:2:yes``)."""
    cells = []
    for item in text.split(","):
        try:
            method, noise, payload = item.split(":")
            cell = Cell(method, float(noise), {"yes": True, "no": False}[payload])
        except (ValueError, KeyError):
            raise SystemExit(f"--cells: {item!r} is not method:noise:yes|no") from None
        if cell.method not in METHODS or cell.noise not in NOISE:
            raise SystemExit(f"--cells: {item!r}: method in {METHODS}, noise in {NOISE}")
        cells.append(cell)
    return cells


def failure_lines(cell: Cell, i: int, n: int) -> list[str]:
    """Run ``i`` of ``cell`` again, and say what its identifications and loss-of-control events were."""
    m0 = float(tip_masses(n)[i])
    cfg = config_of(cell, m0)
    r = simulate(cfg, seed=i)
    c = cfg.plant
    head = (
        f"{cell.method} {cell.noise:g}x payload={'yes' if cell.payload else 'no'} seed {i}: tip mass {m0:.4g} kg,"
        f" true omega0 {omega0_from_tip_mass(m0, stiffness=c.stiffness, length=c.length):.2f} rad/s"
    )
    lines = [head]
    truth = truth_of(cell, cfg)
    for d in r.summary["identifications"]:
        est = "-" if d["omega0_estimate"] is None else f"{d['omega0_estimate']:.4g}"
        if d["accepted"]:  # the truth at the update, as the table's 'accepted > 2 % off' counts it
            tru = truth(d["t_update"])
            mark = " OFF" if abs(d["omega0_estimate"] / tru - 1.0) > OFF else ""
            err = 100 * (d["omega0_estimate"] / tru - 1.0)
            est += f" at {d['t_update']:.3f} s (true {tru:.4g}, {err:+.2f} %{mark})"
        lines.append(f"    {d['reason']} at {d['t_start']:.3f} s: {d['verdict']} {est} {d['failure'] or ''}")
    lines += [
        f"    {e['type']} at {e['t']:.3f} s {e.get('response', '')}"
        for e in r.events
        if e["type"] in ("loss_of_control", "control_recovered")
    ]
    return lines


def failed(row: dict[str, Any]) -> bool:
    """A run that misses a target of issue 9: an accepted estimate off, a spurious re-identification, a failed
    end, a wrong final omega0, or a loss of control."""
    return bool(row["off"] or row["spurious"] or row["ends_failed"] or row["final_off"] or row["loss"])


def table(results: dict[Cell, list[dict[str, Any]]], n: int) -> list[str]:
    lines: list[str] = []
    for method in (m for m in METHODS if any(c.method == m for c in results)):
        lines += [
            f"`{method}`:",
            "",
            "| noise | payload change | accepted ids | accepted > 2 % off (of them stale: the arm before a change"
            " inside the window) | re-ids / run without a change (against a"
            " right identified omega0: misfires; after a failed identification: retries) | ends failed"
            " | final omega0 > 2 % off | change detected | max theta_m_ref step at a retune [mrad] (p99 at any"
            " sample) | max voltage step at a retune [V] | retunes into saturation (of them onto an amplifier"
            " clipping already) | loss of control |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for cell in (c for c in results if c.method == method):
            rows = results[cell]
            acc = sum(r["accepted"] for r in rows)
            off = sum(r["off"] for r in rows)
            stale = sum(r["stale"] for r in rows)
            rate = f"{100 * off / acc:.1f} % ({off}/{acc}{f'; stale {stale}' if stale else ''})" if acc else "-"
            det = f"{100 * np.mean([r['detected'] for r in rows]):.0f} %" if cell.payload else "-"
            lines.append(
                f"| {cell.noise:g}x | {'yes' if cell.payload else 'no'} | {acc} | {rate}"
                f" | {np.mean([r['spurious'] for r in rows]):.2f} ({np.mean([r['misfires'] for r in rows]):.2f};"
                f" {np.mean([r['retries'] for r in rows]):.2f})"
                f" | {100 * np.mean([r['ends_failed'] for r in rows]):.1f} %"
                f" | {100 * np.mean([r['final_off'] for r in rows]):.1f} % | {det}"
                f" | {1e3 * max(r['step'] for r in rows):.1f} ({1e3 * np.median([r['noise_step'] for r in rows]):.2f})"
                f" | {max(r['dv'] for r in rows):.2f} | {sum(r['sat_at_retune'] for r in rows)}"
                f" ({sum(r['sat_onto_clipping'] for r in rows)})"
                f" | {100 * np.mean([r['loss'] for r in rows]):.1f} % |"
            )
        lines.append("")
    return lines


def write_section(path: Path, section: str) -> None:
    """Replace this bench's section of ``path`` (append it if absent); other sections stay."""
    sections.write_section(path, section, begin=BEGIN, end=END)


def change_phases(noise: float, n: int, phases: int, extra: tuple[tuple[str, Any], ...]) -> list[str]:
    """Accepted identifications more than 2 % off (and the stale ones) with the payload change at ``phases``
    times spread over one move period (1.5 s) from the scenario's, both methods: does a share of stale
    acceptances come from where the change falls in the schedule?"""
    lines = [f"Payload change at {phases} phases of the moves, {noise:g}x noise, {n} runs each (batch engine):", "",
             "| method | change at [s] | accepted | > 2 % off (stale) |", "|---|---|---|---|"]
    for method in METHODS:
        tot = off = stale = 0
        for j in range(phases):
            cell = Cell(method, noise, True, extra, CHANGE_TIME + 1.5 * j / phases)
            rows = batch_runs(cell, n)
            a, o, st = (sum(r[k] for r in rows) for k in ("accepted", "off", "stale"))
            tot, off, stale = tot + a, off + o, stale + st
            lines.append(f"| {method} | {cell.change_time:.2f} | {a} | {o} ({st}) |")
        lines.append(f"| {method} | all | {tot} | {off} ({stale}): {100 * off / max(tot, 1):.2f} % |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=200, help="runs per cell (default 200, the issue's minimum)")
    ap.add_argument("--quick", action="store_true", help="16 runs per cell: a smoke test, not the figures")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--label", default="", help="a note on the code measured (e.g. the commit), shown in the heading")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file (bench/RESULTS.md)")
    ap.add_argument("--cells", help="only these cells, method:noise:yes|no comma-separated (a diagnostic: no --out)")
    ap.add_argument("--failures", action="store_true", help="list each run that misses a target, with its story")
    ap.add_argument("--saturated-retunes", action="store_true",
                    help="list each retune into saturation: the 5 voltages before it, its own, the run's chatter")
    ap.add_argument("--change-phases", type=int, metavar="K",
                    help="only: the payload cells at --noise-of-phases with the change at K phases of one move period"
                    " (where the change falls against the schedule)")
    ap.add_argument("--noise-of-phases", type=float, default=5.0, help="noise factor of --change-phases (5)")
    ap.add_argument(
        "--engine", choices=("single", "batch"), default="single",
        help="single: simulate() per run in --workers processes (the table's default: independent of the batch"
        " engine); batch: flexarm_core.batch in this process, bit-identical, several times faster (to iterate)",
    )  # fmt: skip
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a parameter for every run on top of the cell's (e.g. estimator.settle_extension=0)")
    args = ap.parse_args()
    n = 16 if args.quick else args.runs
    extra = tuple(checked_sets(args.set).items())
    if args.change_phases:
        print("\n".join(change_phases(args.noise_of_phases, n, args.change_phases, extra)))
        return
    cells = [Cell(m, k, p, extra) for m in METHODS for k in NOISE for p in (False, True)]
    if args.cells:
        if args.out is not None:
            raise SystemExit("--cells measures part of the table: it cannot --out the section")
        cells = [dataclasses.replace(c, extra=extra) for c in parse_cells(args.cells)]
    tasks = [(cell, i, n) for cell in cells for i in range(n)]
    results: dict[Cell, list[dict[str, Any]]] = {cell: [] for cell in cells}
    t0 = time.perf_counter()
    if args.engine == "batch":
        for cell in cells:
            results[cell] = batch_runs(cell, n)
            print(f"{cell}: {n} runs, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            for done, (cell, row) in enumerate(pool.map(_task, tasks, chunksize=8), 1):
                results[cell].append(row)
                if done % max(1, len(tasks) // 20) == 0:  # progress on stderr: runs take minutes on a shared machine
                    print(f"{done}/{len(tasks)} runs, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    if args.failures:
        bad = [(cell, i) for cell in cells for i, row in enumerate(results[cell]) if failed(row)]
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            for lines in pool.map(failure_lines, [c for c, _ in bad], [i for _, i in bad], [n] * len(bad)):
                print("\n".join(lines), file=sys.stderr)
    if args.saturated_retunes:
        for cell in cells:
            for i, row in enumerate(results[cell]):
                for r in row["clipped_retunes"]:
                    u = " ".join(f"{v:+.2f}" for v in r["u"])
                    print(f"{cell.method} {cell.noise:g}x {'change' if cell.payload else 'no change'} run {i}:"
                          f" retune at {r['t']:.3f} s, omega0 {r['omega0']:.2f} rad/s, u [V] {u} (the last at the"
                          f" retune), theta_m_ref step {1e3 * r['ref_step']:+.1f} mrad; the run's median |u step|"
                          f" {row['median_u_step']:.2f} V", file=sys.stderr)
    masses = tip_masses(n)
    w_hi, w_lo = omega0_from_tip_mass(masses[0]), omega0_from_tip_mass(masses[-1])
    cmd = "python bench/bench_trust.py" + (" --quick" if args.quick else f" --runs {n}")
    cmd += f" --cells {args.cells}" if args.cells else ""
    cmd += " --engine batch" if args.engine == "batch" else ""
    cmd += "".join(f" --set {item}" for item in args.set)
    how = "the batch engine in one process" if args.engine == "batch" else f"{args.workers} worker processes"
    section = "\n".join([
        "## Trust: identification and retune over the whole payload range" + (f" ({args.label})" if args.label else ""),
        "",
        f"Command: `{cmd}`: {len(tasks)} runs of {DURATION:g} s in {wall:.0f} s wall clock with {how}"
        f" ({len(tasks) * DURATION / wall:.0f} simulated s per s; the machine was shared with"
        f" other jobs). {platform.platform()}, Python {platform.python_version()}, numpy {np.__version__}.",
        "",
        f"Per cell {n} runs: seed i, tip mass i of {n} log-spaced over [{masses[0]:g}, {masses[-1]:g}] kg (true"
        f" omega0 {w_hi:.1f} to {w_lo:.2f} rad/s), initial guess 9 rad/s, the payload-change scenario's moves,"
        f" automatic re-identification on; with a payload change the mass doubles at {CHANGE_TIME:g} s (halves"
        " where doubling leaves the range). Truth = the plant's omega0 at the identification's update.",
        "'accepted > 2 % off': share of accepted identifications, of them 'stale': within 2 % of the arm at the"
        " window's start, the payload changed inside the window (an estimate of the arm before it, accepted before"
        " the monitor, which does not judge while identifying, could see the change); 're-ids' (reason residual,"
        " command, move or provisional: a move that started unidentified, a failed window after provisional"
        " retunes): re-identifications without a payload"
        " change (before it, in the payload cells); in brackets, first those that fired while the omega0 in use had"
        " been identified in the run and was within 2 % of the truth (misfires: the monitor firing on noise, the"
        " issue's 'spurious'), then those that fired while the identification before them had failed (retries:"
        " the omega0 in use was the first tuning or one the data no longer confirmed); 'ends failed': the last"
        " identification was not accepted;"
        " 'final omega0 > 2 % off': the omega0 the controller ended on; the theta_m_ref step is the change of the"
        " per-sample increment at the retune sample (in brackets: its p99 over all samples, the noise level),"
        " retunes within 2 samples after a loss of control excluded (its fallback steps theta_m_ref on purpose);"
        " 'retunes into saturation': retune samples where the amplifier clipped (in brackets: of them, those"
        " where it had clipped at the sample before as well, the retune did not drive it there).",
        "",
        *table(results, n),
    ])  # fmt: skip
    print(section)
    if args.out is not None:
        write_section(args.out, section)


if __name__ == "__main__":
    main()

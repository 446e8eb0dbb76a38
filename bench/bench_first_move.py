"""The price of not knowing omega0: the first move against a loop that knows it.

    python bench/bench_first_move.py --out bench/RESULTS.md   # 12 omega0 x 20 seeds x 2 noises (~10 min, 2 workers)
    python bench/bench_first_move.py --quick                  # 4 seeds, prints only
    python bench/bench_first_move.py --validate               # the issue's 15.2 rad/s row (seed 1)
    python bench/bench_first_move.py --guess-sweep --out bench/RESULTS.md   # the first controller's omega0
    python bench/bench_first_move.py --from-request --out bench/RESULTS.md  # counted from the request (5 seeds)

``--from-request`` (bench/first_move_request.py): every loop's first move counted from its request at t = 0
against the known-omega0 loop moving at once, 4 s runs, and the payload change's move from its request.

For 12 true omega0 from 8 to 30 rad/s (set through ``plant.tip_mass``, eq 5) x ``--seeds`` seeds
at 1x and 2x the default strain-gauge noise, each loop runs the paper's 1 rad, 1 s move with the
same seed (the same sensor noise) and is judged by the RMS of the TRUE tip minus the reference
over the move's first 1.5 s (``moves[0].simulation_only.true_rms_tip_error`` of the summary):

known
    ``controller.omega0_initial`` = truth, ``controller.adapt=false``: the limit of this structure.
paper
    ``paper-exp1`` (guess 9 rad/s, freeze at Delta = 0.5 s).
defaults
    ``Config()``, whatever the core's defaults are (since 2026-12-24: the early update with the re-planned
    reference and provisional retunes from 0.12 s, i.e. the early+replan loop, the move at once).
early
    the defaults on the paper's schedule without the re-plan (:data:`UNHELD`: the freeze at Delta, the
    nominal reference; the base of the loops below) with ``estimator.early_update=true``.
early+replan
    the same with ``controller.replan=true`` and ``controller.provisional_start=0.12`` (the defaults'
    loop in a 2 s run).

``--loops early,early+replan`` runs only those loops (and the known one) and prints.
``--set KEY=VALUE`` (repeatable) overrides the loops' settings (an exploration: with ``--loops``),
``--noise 1,2,4`` the noise factors.
``--payload-breakdown`` prints where the payload change's move-2 error comes from (1x noise, ``--seeds``):
each (omega0, seed) by when the re-identification's update lands (never detected / before the first move
after the change / during it / none), with the detection time, the omega0 in use at that move's start and the tip error
there against the known loop's.

The ratio adaptive/known is taken per (omega0, seed, noise), then median and p95 over all of them.
``pre-update share``: the fraction of the squared error of the 1.5 s that falls before the update
(where the error comes from). ``oracle``: the known loop's omega0 applied by hand at a fixed time
(no estimator at all), the bound an identification finishing at that time can reach.
Payload change: the payload-change scenario (27.7 g -> the mass of the cell's omega0 at 3.7 s; moves at
0, 1.5, 3, 4.5 s: the change falls in move 2), and the same without the re-plan and provisional retunes,
each judged on the first move that starts after the change against its known-omega0 shadow
(:func:`flexarm_core.run.known_shadow.shadow_columns`: the truth from the start, retuned to it at the
change's sample, the same sensor noise). Every run of the main table is :func:`flexarm_core.simulate` in
a pool of at most 2 processes; divergence detection is left at its default.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread per worker on 2 shared cores

import argparse
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sections  # bench/, this script's directory
from first_move_payload import NOREPLAN, payload_case, payload_run, payload_table
from first_move_request import payload_request_table, payload_rows, request_rows, request_table
from first_move_runs import (
    LOOPS,
    NO_SHADOW,
    WINDOW,
    cfg_for,
    known_overrides,
    loop_spec,
    move_rms,
    q,
    run_session,
    window_rms,
)

from flexarm_core import Config, apply_overrides, scenario_config
from flexarm_core.config.overrides import parse_sets
from flexarm_core.config.params import tip_mass_from_omega0

OMEGA0 = tuple(float(w) for w in np.round(np.linspace(8.0, 30.0, 12), 3))
NOISE = (1.0, 2.0)  # x the default torque noise
ORACLE_TIMES = (0.02, 0.05, 0.08, 0.1, 0.14, 0.2)  # s after the move's start
BEGIN, END = "<!-- bench_first_move:begin -->", "<!-- bench_first_move:end -->"
def one(args: tuple[Any, ...]) -> dict[str, Any]:
    """(omega0, noise, seed[, loops, overrides]): the row of one case."""
    w, noise, seed = args[:3]
    loops = args[3] if len(args) > 3 else LOOPS
    sets = args[4] if len(args) > 4 else {}
    first = {"run.duration": 2.0}
    out: dict[str, Any] = {"omega0": w, "noise": noise, "seed": seed}
    known_cfg = cfg_for(Config(), w, noise, {**first, **known_overrides(w)})
    known = run_session(known_cfg, seed)
    out["known"] = move_rms(known, 0)[0]
    for name in LOOPS:
        if name not in loops:
            continue
        base, extra = loop_spec(name, sets)
        # "defaults" keeps its own run length
        s = run_session(cfg_for(base, w, noise, {**extra} if name == "defaults" else {**first, **extra}), seed)
        out[name], out[name + "_pre"] = move_rms(s, 0)
        summ = s.result().summary
        out[name + "_t_update"] = summ["t_update"] if summ["identifications"][0]["accepted"] else None
        out[name + "_verdict"] = summ["identifications"][0]["verdict"]
        out[name + "_max_u"] = summ["max_abs_voltage"]
    if loops != LOOPS:
        return out
    if seed == 0 and noise == 1.0:  # the oracle: no estimator, the truth by hand at a fixed time
        for tu in ORACLE_TIMES:
            cfg = cfg_for(Config(), w, noise, {**first, "controller.adapt": False})
            out[f"oracle_{tu}"] = move_rms(run_session(cfg, seed, retune_at=tu), 0)[0]
    # payload change: 27.7 g -> this omega0's mass during move 2; the first move that starts after it judged,
    # with the scenario's re-plan and without it
    extra = {"payload.new_tip_mass": tip_mass_from_omega0(w), "sensors.torque_noise_std":
             noise * Config().sensors.torque_noise_std}  # fmt: skip
    for key, more in (("pc", {}), ("pc_noreplan", NOREPLAN)):
        ad, known, index = payload_run(apply_overrides(scenario_config("payload-change"), {**extra, **more}), seed)
        out[key + "_adaptive"] = move_rms(ad, index)[0]
        out[key + "_known"] = window_rms(known, ad.result().summary["moves"][index]["t_start"])
    return out


def table(rows: list[dict[str, Any]], seeds: int) -> list[str]:
    lines = [
        f"First move, RMS of the true tip minus the reference over the move's first {WINDOW} s;"
        f" {len(OMEGA0)} omega0 from 8 to 30 rad/s x {seeds} seeds; ratio = adaptive / known-omega0 loop"
        " (same seed), median and p95 over omega0 x seeds. Times: median of the accepted first updates.",
        "",
        "| noise | loop | known [mrad] median | adaptive [mrad] median | ratio median | ratio p95 |"
        " update [s since run start] median (accepted) | pre-update share median | max abs u [V] max |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    loops = [n for n in LOOPS if n in rows[0]]
    noises = sorted({r["noise"] for r in rows})
    for noise in noises:
        rs = [r for r in rows if r["noise"] == noise]
        for name in loops:
            ratio = [r[name] / r["known"] for r in rs]
            tus = [r[name + "_t_update"] for r in rs if r[name + "_t_update"] is not None]
            lines.append(
                f"| {noise:g}x | {name} | {1e3 * q([r['known'] for r in rs], 50):.3g} |"
                f" {1e3 * q([r[name] for r in rs], 50):.3g} | {q(ratio, 50):.0f} | {q(ratio, 95):.0f} |"
                f" {q(tus, 50):.3f} ({len(tus)}/{len(rs)}) | {q([r[name + '_pre'] for r in rs], 50):.2f} |"
                f" {max(r[name + '_max_u'] for r in rs):.1f} |"
            )
        if "pc_known" not in rows[0]:
            continue
        for key, label in (("pc", "the scenario's"), ("pc_noreplan", "no re-plan")):
            pc = [r[key + "_adaptive"] / r[key + "_known"] for r in rs]
            lines.append(
                f"| {noise:g}x | payload change (first move after it, {label}) |"
                f" {1e3 * q([r[key + '_known'] for r in rs], 50):.3g} |"
                f" {1e3 * q([r[key + '_adaptive'] for r in rs], 50):.3g} | {q(pc, 50):.1f} | {q(pc, 95):.1f} | | | |"
            )
    lines += ["", "First identification's verdict (supervisor.Verdict) where it was not accepted, count per"
              " noise over omega0 x seeds:", "", "| noise | loop | not accepted: verdict (omega0 [rad/s] of each) |",
              "| --- | --- | --- |"]  # fmt: skip
    for noise in noises:
        for name in loops:
            bad = [r for r in rows if r["noise"] == noise and r[name + "_verdict"] != "accept"]
            verdicts = sorted({r[name + "_verdict"] for r in bad})
            cell = "; ".join(f"{v}: {sum(r[name + '_verdict'] == v for r in bad)} ("
                             + ", ".join(f"{r['omega0']:g}" for r in bad if r[name + "_verdict"] == v) + ")"
                             for v in verdicts)  # fmt: skip
            lines.append(f"| {noise:g}x | {name} | {cell or 'none'} |")
    if "pc_known" not in rows[0]:
        return lines
    lines += ["", "Per omega0 at 1x noise: known [mrad], ratio of each loop (median over seeds):", "",
              "| omega0 [rad/s] | known [mrad] | " + " | ".join(LOOPS) + " | early update [s] |",
              "| --- | --- |" + " --- |" * (len(LOOPS) + 1)]  # fmt: skip
    for w in OMEGA0:
        rs = [r for r in rows if r["noise"] == 1.0 and r["omega0"] == w]
        tus = [r["early_t_update"] for r in rs if r["early_t_update"] is not None]
        lines.append(f"| {w:g} | {1e3 * q([r['known'] for r in rs], 50):.3g} | "
                     + " | ".join(f"{q([r[n] / r['known'] for r in rs], 50):.0f}" for n in LOOPS)
                     + f" | {q(tus, 50):.3f} |")  # fmt: skip
    orc = [r for r in rows if "oracle_0.1" in r]
    lines += ["", "Oracle (seed 0, 1x): the true omega0 applied by hand (bumpless reinit) at time t of the move;"
              " ratio to the known loop, median over omega0 [min, max]:", "",
              "| t [s] | " + " | ".join(f"{tu:g}" for tu in ORACLE_TIMES) + " |",
              "| --- |" + " --- |" * len(ORACLE_TIMES)]  # fmt: skip
    cells = []
    for tu in ORACLE_TIMES:
        ratio = [r[f"oracle_{tu}"] / r["known"] for r in orc]
        cells.append(f"{q(ratio, 50):.1f} [{min(ratio):.1f}, {max(ratio):.1f}]")
    lines.append("| ratio | " + " | ".join(cells) + " |")
    return lines


GUESSES = (9.0, 10.9, 15.0, 20.0, 30.0)  # 10.9: 1/omega0^2 in the middle of the band's (the feedforward's minimax)
G_BEGIN, G_END = "<!-- bench_first_move_guess:begin -->", "<!-- bench_first_move_guess:end -->"
R_BEGIN, R_END = "<!-- bench_first_move_request:begin -->", "<!-- bench_first_move_request:end -->"


def guess_case(args: tuple[float, float, bool]) -> tuple[float, float, bool, float, float, float]:
    """(omega0, guess, early, adaptive RMS [rad], known RMS [rad], max |u| [V]) of the first move, seed 0, 1x noise."""
    w, g, early = args
    known_cfg = cfg_for(Config(), w, 1.0, {"controller.omega0_initial": w, "controller.adapt": False})
    known = move_rms(run_session(known_cfg, 0), 0)
    cfg = cfg_for(Config(), w, 1.0, {"controller.omega0_initial": g, "estimator.early_update": early})
    s = run_session(cfg, 0)
    return w, g, early, move_rms(s, 0)[0], known[0], s.result().summary["max_abs_voltage"]


def guess_table(rows: list[tuple[float, float, bool, float, float, float]]) -> list[str]:
    lines = [
        "The first controller's omega0 (``controller.omega0_initial``) across the band, seed 0, 1x noise: ratio"
        " to the known loop over 8-30 rad/s and the largest |u| (10 V = saturated).",
        "",
        "| guess [rad/s] | update | ratio median | ratio max | max abs u [V] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for early in (False, True):
        for g in GUESSES:
            rs = [r for r in rows if r[1] == g and r[2] == early]
            ratio = [r[3] / r[4] for r in rs]
            lines.append(f"| {g:g} | {'early' if early else 'Delta = 0.5 s'} | {q(ratio, 50):.0f} | {max(ratio):.0f} |"
                         f" {max(r[5] for r in rs):.1f} |")  # fmt: skip
    return lines


def write_section(path: Path, section: str, begin: str = BEGIN, end: str = END) -> None:
    """This bench's sections: the guess sweep goes right after the main section."""
    sections.write_section(path, section, begin=begin, end=end, after=END if begin != BEGIN else None,
                           title="## First move against a known-omega0 loop (bench_first_move.py)")


def validate() -> None:
    """The issue's first table at 15.2 rad/s, seed 1 (measured there with the raw swap, ``controller.retune=none``)."""
    p1 = scenario_config("paper-exp1")
    cases = {
        "known (issue: 0.12 mrad)": {"controller.omega0_initial": p1.plant.omega0, "controller.adapt": False},
        "paper, retune=none (issue: 44.1)": {"controller.retune": "none"},
        "early update, retune=none (issue: 20.4)": {"controller.retune": "none", "estimator.early_update": True},
        "fixed omega0 = 9 (issue: 52.1)": {"controller.adapt": False},
        "paper, today's reinit": {},
        "early update, today's reinit": {"estimator.early_update": True},
    }
    for name, extra in cases.items():
        rms = move_rms(run_session(apply_overrides(p1, {**NO_SHADOW, **extra}), 1), 0)[0]
        print(f"{name:<42} {1e3 * rms:.2f} mrad")


def from_request(args: argparse.Namespace, ap: argparse.ArgumentParser) -> None:
    """``--from-request``: every loop's (or ``--loops``') first move from the request, its own section."""
    seeds = 4 if args.quick else (5 if args.seeds is None else args.seeds)
    loops = tuple(n for n in LOOPS if n in args.loops.split(",")) if args.loops else LOOPS
    if args.loops and not loops:
        ap.error(f"--loops takes names from {', '.join(LOOPS)}")
    if args.set:
        ap.error("--from-request runs the loops as defined (no --set)")
    noises = tuple(float(x) for x in args.noise.split(",")) if args.noise else NOISE
    t0 = time.perf_counter()
    rows = request_rows(loops, OMEGA0, seeds, noises, args.workers)
    lines = request_table(rows, seeds)
    if not args.loops or args.payload:
        pc = payload_rows(OMEGA0, seeds, noises, args.workers)
        lines += ["", *payload_request_table(pc, seeds)]
        rows += pc
    lines += ["", f"{len(rows)} cases in {time.perf_counter() - t0:.0f} s on {platform.machine()} ({os.cpu_count()}"
              " cores, shared with other jobs): `python bench/bench_first_move.py --from-request"
              + (" --quick" if args.quick else f" --seeds {seeds}") + (f" --loops '{args.loops}'" if args.loops else "")
              + (f" --noise {args.noise}" if args.noise else "")
              + (" --payload" if args.payload else "") + "`"]  # fmt: skip
    section = "\n".join(lines)
    print(section)
    if args.out:
        write_section(args.out, section, R_BEGIN, R_END)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, help="seeds per omega0 (default 20; 5 with --from-request)")
    ap.add_argument("--from-request", action="store_true",
                    help="only the figures counted from the request (every loop and the payload change's move,"
                    " 4 s from the request; its own section)")
    ap.add_argument("--quick", action="store_true", help="4 seeds")
    ap.add_argument("--payload", action="store_true", help="with --from-request --loops: the payload change's move too")
    ap.add_argument("--workers", type=int, default=2, help="process pool size (at most 2)")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file (bench/RESULTS.md)")
    ap.add_argument("--guess-sweep", action="store_true", help="only the first controller's omega0 across the band")
    ap.add_argument("--validate", action="store_true", help="only the issue's first table at 15.2 rad/s, seed 1")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override the loops' settings (with --loops; prints only)")
    ap.add_argument("--noise", help="comma-separated noise factors (default 1,2; with --loops)")
    ap.add_argument("--payload-breakdown", action="store_true", help="only the payload change's error sources")
    ap.add_argument("--loops", help=f"comma-separated subset of {', '.join(LOOPS)} (and the known loop); prints only")
    args = ap.parse_args()
    if args.validate:
        validate()
        return
    if args.from_request:
        from_request(args, ap)
        return
    args.seeds = 20 if args.seeds is None else args.seeds
    if args.payload_breakdown:
        extra = tuple(parse_sets(args.set).items())
        cases = [(w, s, extra) for w in OMEGA0 for s in range(4 if args.quick else args.seeds)]
        with ProcessPoolExecutor(max_workers=max(1, min(2, args.workers))) as pool:
            print("\n".join(payload_table(list(pool.map(payload_case, cases, chunksize=4)))))
        return
    if args.guess_sweep:
        cases = [(w, g, e) for e in (False, True) for g in GUESSES for w in OMEGA0]
        with ProcessPoolExecutor(max_workers=max(1, min(2, args.workers))) as pool:
            text = "\n".join(guess_table(list(pool.map(guess_case, cases, chunksize=4))))
        text += "\n\n`python bench/bench_first_move.py --guess-sweep`"
        print(text)
        if args.out:
            write_section(args.out, text, G_BEGIN, G_END)
        return
    seeds = 4 if args.quick else args.seeds
    loops = tuple(n for n in LOOPS if n in args.loops.split(",")) if args.loops else LOOPS
    if args.loops and (not loops or args.out):
        ap.error(f"--loops takes names from {', '.join(LOOPS)} and writes no file (the section needs every loop)")
    if (args.set or args.noise) and not args.loops:
        ap.error("--set and --noise explore: give --loops too (the section is written with the loops as defined)")
    sets = parse_sets(args.set)
    apply_overrides(Config(), sets)  # a bad key or value: its ParamError now, not in a worker
    noises = tuple(float(x) for x in args.noise.split(",")) if args.noise else NOISE
    tasks = [(w, noise, s, loops, sets) for noise in noises for w in OMEGA0 for s in range(seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, min(2, args.workers))) as pool:
        rows = list(pool.map(one, tasks, chunksize=4))
    wall = time.perf_counter() - t0
    lines = table(rows, seeds)
    lines += ["", f"{len(tasks)} cases in {wall:.0f} s on {platform.machine()} ({os.cpu_count()} cores, shared with"
              " other jobs): `python bench/bench_first_move.py" + (" --quick" if args.quick else "")
              + (f" --loops '{args.loops}'" if args.loops else "") + "".join(f" --set {kv}" for kv in args.set)
              + (f" --noise {args.noise}" if args.noise else "") + "`"]  # fmt: skip
    section = "\n".join(lines)
    print(section)
    if args.out:
        write_section(args.out, section)


if __name__ == "__main__":
    main()

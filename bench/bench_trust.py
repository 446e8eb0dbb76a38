"""Can a retune be trusted? Identification, re-identification and retune figures over the whole payload range.

    python bench/bench_trust.py --out bench/RESULTS.md   # 200 runs per cell, 16 cells (~20 min on 2 loaded cores)
    python bench/bench_trust.py --quick                  # 16 runs per cell, prints only

Issue 9, "What must be shown", 2nd bullet. Each cell is (method, noise, payload change
or not) and holds ``--runs`` 10 s runs: run i has seed i and a tip mass on a log grid
over the WHOLE allowed range of ``plant.tip_mass`` (omega0 80 down to 2.5 rad/s), with
the payload-change scenario's four moves, the initial guess 9 rad/s and automatic
re-identification on. With a payload change the mass doubles at 2.2 s (halves where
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
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sections  # bench/, this script's directory

from flexarm_core import PARAM_SPECS, Config, apply_overrides, omega0_from_tip_mass, scenario_config, simulate

METHODS = ("algebraic", "svf-ls")
NOISE = (1.0, 2.0, 5.0, 10.0)  # x the default torque noise (1e-5 N m)
OFF = 0.02  # "more than 2 % off the truth" (issue 9)
CHANGE_TIME = 2.2  # s, as in the payload-change scenario
DURATION = 10.0  # s
BEGIN, END = "<!-- bench_trust:begin -->", "<!-- bench_trust:end -->"


@dataclass(frozen=True)
class Cell:
    method: str
    noise: float
    payload: bool


def tip_masses(n: int) -> np.ndarray:
    """``n`` tip masses [kg], log-spaced over the whole allowed range (even steps in omega0's log)."""
    spec = PARAM_SPECS["plant.tip_mass"]
    assert spec.low is not None and spec.high is not None
    return np.geomspace(spec.low, spec.high, n)


def new_mass(m: float) -> float:
    high = PARAM_SPECS["plant.tip_mass"].high
    assert high is not None
    return 2.0 * m if 2.0 * m <= high else 0.5 * m


def config_of(cell: Cell, tip_mass: float) -> Config:
    noise = PARAM_SPECS["sensors.torque_noise_std"]
    default_noise = Config().sensors.torque_noise_std
    assert noise.high is not None and cell.noise * default_noise <= noise.high
    return apply_overrides(
        scenario_config("payload-change"),
        {
            "plant.tip_mass": tip_mass,
            "estimator.method": cell.method,
            "estimator.auto_reidentify": True,
            "sensors.torque_noise_std": cell.noise * default_noise,
            "run.duration": DURATION,
            "payload.change_time": CHANGE_TIME if cell.payload else None,
            "payload.new_tip_mass": new_mass(tip_mass),
            "run.known_shadow_max": 0.0,  # the known-omega0 replay adds a figure, not a behaviour: skip its cost
        },
    )


def one_run(cell: Cell, i: int, n: int) -> dict[str, Any]:
    """The figures of run ``i`` of ``n`` in ``cell`` (plain floats and lists: cheap to pickle)."""
    m0 = float(tip_masses(n)[i])
    cfg = config_of(cell, m0)
    r = simulate(cfg, seed=i)
    c, s = cfg.plant, r.summary

    def truth(t: float) -> float:
        m = cfg.payload.new_tip_mass if cell.payload and t >= CHANGE_TIME - 1e-9 else m0
        return omega0_from_tip_mass(m, stiffness=c.stiffness, length=c.length)

    accepted = [(d["omega0_estimate"], truth(d["t_update"])) for d in s["identifications"] if d["accepted"]]
    reids = [d for d in s["identifications"] if d["reason"] != "start"]
    spurious = [d for d in reids if not (cell.payload and d["t_start"] >= CHANGE_TIME - 1e-9)]
    t, ref, u = r.columns["t"], r.columns["theta_m_ref"], r.columns["u"]
    # The retune's step in theta_m_ref: the change of the per-sample increment at the retune sample, so the
    # reference's own motion (up to ~5 mrad per sample in a move) cancels; noise does not.
    d2 = np.abs(np.diff(ref, 2))  # d2[k - 2] belongs to sample k
    du = np.abs(np.diff(u))  # du[k - 1] belongs to sample k
    steps, dvs, sat = [], [], 0
    for e in r.events:
        if e["type"] != "omega0_update":
            continue
        k = int(np.searchsorted(t, e["t"] - 1e-9))
        if 2 <= k < t.size:
            steps.append(float(d2[k - 2]))
            dvs.append(float(du[k - 1]))
            sat += int(abs(u[k]) >= c.voltage_limit)
    last = s["identifications"][-1]
    final_truth = truth(float(t[-1]))
    return {
        "accepted": len(accepted),
        "off": sum(abs(est / tru - 1.0) > OFF for est, tru in accepted),
        "spurious": len(spurious),
        "detected": any(d["t_start"] >= CHANGE_TIME - 1e-9 for d in reids) if cell.payload else None,
        "ends_failed": not last["accepted"],
        "final_off": abs(s["omega0_final"] / final_truth - 1.0) > OFF,
        "step": max(steps, default=0.0),
        "dv": max(dvs, default=0.0),
        "sat_at_retune": sat,
        "noise_step": float(np.quantile(d2, 0.99)),  # the same figure at an ordinary sample (p99 of the run)
        "loss": s.get("loss_of_control") is not None,
    }


def _task(args: tuple[Cell, int, int]) -> tuple[Cell, dict[str, Any]]:
    cell, i, n = args
    return cell, one_run(cell, i, n)


def table(results: dict[Cell, list[dict[str, Any]]], n: int) -> list[str]:
    lines: list[str] = []
    for method in METHODS:
        lines += [
            f"`{method}`:",
            "",
            "| noise | payload change | accepted ids | accepted > 2 % off | spurious re-ids / run | ends failed"
            " | final omega0 > 2 % off | change detected | max theta_m_ref step at a retune [mrad] (p99 at any"
            " sample) | max voltage step at a retune [V] | retunes into saturation | loss of control |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for cell in (c for c in results if c.method == method):
            rows = results[cell]
            acc = sum(r["accepted"] for r in rows)
            off = sum(r["off"] for r in rows)
            rate = f"{100 * off / acc:.1f} % ({off}/{acc})" if acc else "-"
            det = f"{100 * np.mean([r['detected'] for r in rows]):.0f} %" if cell.payload else "-"
            lines.append(
                f"| {cell.noise:g}x | {'yes' if cell.payload else 'no'} | {acc} | {rate}"
                f" | {np.mean([r['spurious'] for r in rows]):.2f}"
                f" | {100 * np.mean([r['ends_failed'] for r in rows]):.1f} %"
                f" | {100 * np.mean([r['final_off'] for r in rows]):.1f} % | {det}"
                f" | {1e3 * max(r['step'] for r in rows):.1f} ({1e3 * np.median([r['noise_step'] for r in rows]):.2f})"
                f" | {max(r['dv'] for r in rows):.2f} | {sum(r['sat_at_retune'] for r in rows)}"
                f" | {100 * np.mean([r['loss'] for r in rows]):.1f} % |"
            )
        lines.append("")
    return lines


def write_section(path: Path, section: str) -> None:
    """Replace this bench's section of ``path`` (append it if absent); other sections stay."""
    sections.write_section(path, section, begin=BEGIN, end=END)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=200, help="runs per cell (default 200, the issue's minimum)")
    ap.add_argument("--quick", action="store_true", help="16 runs per cell: a smoke test, not the figures")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--label", default="", help="a note on the code measured (e.g. the commit), shown in the heading")
    ap.add_argument("--out", type=Path, help="write the section into this markdown file (bench/RESULTS.md)")
    args = ap.parse_args()
    n = 16 if args.quick else args.runs
    cells = [Cell(m, k, p) for m in METHODS for k in NOISE for p in (False, True)]
    tasks = [(cell, i, n) for cell in cells for i in range(n)]
    results: dict[Cell, list[dict[str, Any]]] = {cell: [] for cell in cells}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for done, (cell, row) in enumerate(pool.map(_task, tasks, chunksize=8), 1):
            results[cell].append(row)
            if done % max(1, len(tasks) // 20) == 0:  # progress on stderr: runs take minutes on a shared machine
                print(f"{done}/{len(tasks)} runs, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    masses = tip_masses(n)
    w_hi, w_lo = omega0_from_tip_mass(masses[0]), omega0_from_tip_mass(masses[-1])
    cmd = "python bench/bench_trust.py" + (" --quick" if args.quick else f" --runs {n}")
    section = "\n".join([
        "## Trust: identification and retune over the whole payload range" + (f" ({args.label})" if args.label else ""),
        "",
        f"Command: `{cmd}`: {len(tasks)} runs of {DURATION:g} s in {wall:.0f} s wall clock with {args.workers}"
        f" worker processes ({len(tasks) * DURATION / wall:.0f} simulated s per s; the machine was shared with"
        f" other jobs). {platform.platform()}, Python {platform.python_version()}, numpy {np.__version__}.",
        "",
        f"Per cell {n} runs: seed i, tip mass i of {n} log-spaced over [{masses[0]:g}, {masses[-1]:g}] kg (true"
        f" omega0 {w_hi:.1f} to {w_lo:.2f} rad/s), initial guess 9 rad/s, the payload-change scenario's moves,"
        f" automatic re-identification on; with a payload change the mass doubles at {CHANGE_TIME:g} s (halves"
        " where doubling leaves the range). Truth = the plant's omega0 at the identification's update.",
        "'accepted > 2 % off': share of accepted identifications; 'spurious': re-identifications without a payload"
        " change (before it, in the payload cells); 'ends failed': the last identification was not accepted;"
        " 'final omega0 > 2 % off': the omega0 the controller ended on; the theta_m_ref step is the change of the"
        " per-sample increment at the retune sample (in brackets: its p99 over all samples, the noise level);"
        " 'retunes into saturation': retune samples where the amplifier clipped.",
        "",
        *table(results, n),
    ])  # fmt: skip
    print(section)
    if args.out is not None:
        write_section(args.out, section)


if __name__ == "__main__":
    main()

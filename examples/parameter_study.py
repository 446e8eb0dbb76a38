"""A parameter study on a flexarm server through its Python client (server.client.Lab).

How fast and how well does the algebraic estimator find omega0 as the tip mass and the
estimator's freeze time Delta change? Every combination, with a few noise seeds, runs headless
on the server as one job of experiments (fast mode, simulated arm); the client follows the job
(a progress bar on a terminal), and Ctrl-C cancels it on the server. It prints a table, with
how many identifications were accepted and why the others were refused, and saves it as CSV.
Start a server first:

    flexarm serve &
    python examples/parameter_study.py --url http://127.0.0.1:8000 --out study.csv

The operator token, if the server has one, is read from FLEXARM_OPERATOR_TOKEN or --token-file.
"""

from __future__ import annotations

import argparse
import collections
import csv
import itertools
import statistics
import sys
from pathlib import Path
from typing import Any

from server.client import Lab, LabError

TIP_MASSES_KG = (0.02, 0.0277, 0.04, 0.055)
DELTAS_S = (0.3, 0.5, 0.8)
SEEDS = (0, 1)
JOB_MAX = 200  # experiments in one job (the server's limit, POST /api/experiments)


def study_specs(tip_masses: tuple[float, ...], deltas: tuple[float, ...], *, seeds: tuple[int, ...],
                duration_s: float) -> list[dict[str, Any]]:
    """One experiment per (tip mass, Delta, seed), the paper's schedule with the product's acceptance tests on
    (paper-exp1 alone takes every quotient at Delta: nothing would be refused). The study reads no known-omega0
    ratio, so its replay (run.known_shadow_max) is off: it would double the cost of every run."""
    return [{"scenario": "paper-exp1", "seed": seed, "duration_s": duration_s,
             "params": {"plant.tip_mass": m, "estimator.delta": d, "estimator.acceptance": True,
                        "run.known_shadow_max": 0}}
            for m, d, seed in itertools.product(tip_masses, deltas, seeds)]


def run_study(lab: Lab, specs: list[dict[str, Any]], *, progress: bool | None) -> list[dict[str, Any]]:
    """All the experiments as one job (one start-up, one progress bar) per JOB_MAX; the server
    validates the parameters (LabError names a bad one)."""
    results: list[dict[str, Any]] = []
    for first in range(0, len(specs), JOB_MAX):
        results += lab.experiments(specs[first:first + JOB_MAX], progress=progress)
    return results


def summarise(tip_mass: float, delta: float, results: list[dict[str, Any]]) -> dict[str, Any]:
    """One row of the table: the accepted estimates against the simulated plant's true omega0, and
    why the others were refused (an identification refused has no estimate to average)."""
    firsts = [(r["summary"]["identifications"] or [None])[0] for r in results]
    truth = next((f["simulation_only"]["omega0_true"] for f in firsts if f and f.get("simulation_only")), None)
    estimates = [r["summary"]["omega0_estimate"] for r in results if r["summary"]["omega0_estimate"] is not None]
    errors = [abs(e - truth) / truth * 100 for e in estimates] if truth else []
    refused = collections.Counter(
        (f or {}).get("verdict") or "no identification"
        for r, f in zip(results, firsts, strict=True) if r["summary"]["omega0_estimate"] is None)
    # from the first update (or refusal, at the freeze) to the end of its move's window
    # (run-length independent; flexarm_core/run/summary.py)
    rms = [f["after_update"]["rms_tip_error"] for f in firsts if f and f.get("after_update")]
    return {
        "tip_mass_kg": tip_mass,
        "delta_s": delta,
        "omega0_true": round(truth, 3) if truth else None,
        "accepted": f"{len(estimates)}/{len(results)}",
        "omega0_mean": round(statistics.fmean(estimates), 3) if estimates else None,
        "error_pct_max": round(max(errors), 3) if errors else None,
        "rms_tip_error_after_update_rad": statistics.fmean(rms) if rms else None,
        "refused": "; ".join(f"{n} {verdict.replace('_', ' ')}" for verdict, n in sorted(refused.items())),
        "runs": ",".join(r["run_id"] for r in results),
    }


def _f(value: float | None, fmt: str) -> str:
    """A figure, or '-' where none is defined (the row's 'refused' column says why)."""
    return format(value, fmt) if value is not None else format("-", ">" + fmt.split(".")[0])


def print_table(rows: list[dict[str, Any]]) -> None:
    print(f"{'m [kg]':>8} {'Delta [s]':>9} {'w0 true':>8} {'accepted':>8} {'w0 est':>8} {'err max %':>9}"
          f" {'rms tip [rad]':>13}  refused (why)")
    for r in rows:
        print(f"{r['tip_mass_kg']:8.4f} {r['delta_s']:9.2f} {_f(r['omega0_true'], '8.3f')} {r['accepted']:>8} "
              f"{_f(r['omega0_mean'], '8.3f')} {_f(r['error_pct_max'], '9.3f')} "
              f"{_f(r['rms_tip_error_after_update_rad'], '13.2e')}  {r['refused']}")
    if any(r["refused"] for r in rows):
        print("w0 est and err max % are over the accepted identifications; a refused one keeps the guess"
              " (its reason: GET /api/runs/{id}, summary.identifications)")


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(","))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the flexarm server (default %(default)s)")
    parser.add_argument("--token-file", type=Path, default=None, help="file holding the operator token")
    parser.add_argument("--out", default=None, help="write the table as CSV here")
    parser.add_argument("--tip-masses", type=_floats, default=TIP_MASSES_KG, help="comma-separated, kg")
    parser.add_argument("--deltas", type=_floats, default=DELTAS_S, help="comma-separated, s")
    parser.add_argument("--seeds", type=lambda s: tuple(int(x) for x in s.split(",")), default=SEEDS,
                        help="comma-separated noise seeds")
    parser.add_argument("--duration", type=float, default=2.0, help="length of each run, s (default %(default)s)")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (there is none anyway when stderr is not a terminal)")
    args = parser.parse_args(argv)

    try:
        with Lab(args.url, token_file=args.token_file) as lab:
            health = lab.health()
            print(f"server at {args.url}: {health['status']}, loop {health['scheduler']}")
            specs = study_specs(args.tip_masses, args.deltas, seeds=args.seeds, duration_s=args.duration)
            print(f"{len(specs)} runs: {len(args.tip_masses)} tip masses x {len(args.deltas)} Delta x"
                  f" {len(args.seeds)} seeds (--tip-masses, --deltas, --seeds scale it)")
            results = run_study(lab, specs, progress=False if args.no_progress else None)
    except LabError as exc:  # the server's own message: a bad parameter, a budget, no server
        print(f"parameter_study: {exc}", file=sys.stderr)
        return 1
    per_row = len(args.seeds)
    rows = [summarise(m, d, results[i * per_row:(i + 1) * per_row])
            for i, (m, d) in enumerate(itertools.product(args.tip_masses, args.deltas))]
    print_table(rows)
    if args.out:
        with open(args.out, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {args.out}; every run is also recorded on the server (GET /api/runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

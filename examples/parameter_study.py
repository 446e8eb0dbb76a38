"""A parameter study over the REST API, as a lab user would script it.

How fast and how well does the algebraic estimator find omega0 as the tip mass and the
estimator's freeze time Delta change? Each combination is run headless on the server
(POST /api/experiments, fast mode, simulated arm) with a few noise seeds: the server
answers with a job, which the script follows (GET /api/jobs/{id}) until its result is
there; Ctrl-C cancels the job (DELETE). It prints a table and saves it as CSV. Start a
server first:

    flexarm serve &
    python examples/parameter_study.py --url http://127.0.0.1:8000 --out study.csv
"""

from __future__ import annotations

import argparse
import csv
import itertools
import statistics
import sys
import time
from typing import Any

import httpx

TIP_MASSES_KG = (0.02, 0.0277, 0.04, 0.055)
DELTAS_S = (0.3, 0.5, 0.8)
SEEDS = (0, 1, 2)


def omega0_true(tip_mass_kg: float, stiffness: float = 1.6, length: float = 0.5) -> float:
    """sqrt(c / (m L^2)) in rad/s (eq 5 of the paper)."""
    return (stiffness / (tip_mass_kg * length**2)) ** 0.5


def run_batch(client: httpx.Client, tip_mass: float, delta: float) -> list[dict[str, Any]]:
    """One experiment per seed; the server validates the parameters (422 names a bad one)."""
    specs = [{"scenario": "paper-exp1", "seed": seed, "duration_s": 2.0,
              "params": {"plant": {"tip_mass": tip_mass}, "estimator": {"delta": delta}}}
             for seed in SEEDS]
    response = client.post("/api/experiments", json=specs)
    if response.status_code == 422:  # a bad parameter, or over the server's work or disk budget
        raise SystemExit(f"server refused the experiments: {response.json()['detail']}")
    response.raise_for_status()
    return follow(client, response.headers["location"])


def follow(client: httpx.Client, job_url: str) -> list[dict[str, Any]]:
    """Poll the job until it ends; its result is the list of experiment summaries."""
    try:
        while True:
            job = client.get(job_url).json()
            if job["state"] == "done":
                results: list[dict[str, Any]] = job["result"]
                return results
            if job["state"] in ("failed", "cancelled"):
                raise SystemExit(f"job {job['id']} {job['state']}: {job['error']}")
            time.sleep(0.2)
    except KeyboardInterrupt:
        client.delete(job_url)  # do not leave the work running on the server
        raise


def summarise(tip_mass: float, delta: float, results: list[dict[str, Any]]) -> dict[str, Any]:
    truth = omega0_true(tip_mass)
    estimates = [r["summary"]["omega0_estimate"] for r in results]
    errors = [abs(e - truth) / truth * 100 for e in estimates if e is not None]
    # from the first update to the end of its move's window (run-length independent; summary.py)
    after = [r["summary"]["identifications"][0]["after_update"] for r in results]
    rms = [a["rms_tip_error"] if a else None for a in after]
    return {
        "tip_mass_kg": tip_mass,
        "delta_s": delta,
        "omega0_true": round(truth, 3),
        "omega0_mean": round(statistics.fmean(e for e in estimates if e is not None), 3)
        if errors else None,
        "error_pct_max": round(max(errors), 3) if errors else None,
        "rms_tip_error_after_update_rad": statistics.fmean(x for x in rms if x is not None)
        if any(x is not None for x in rms) else None,
        "runs": ",".join(r["run_id"] for r in results),
    }


def print_table(rows: list[dict[str, Any]]) -> None:
    print(f"{'m [kg]':>8} {'Delta [s]':>9} {'w0 true':>8} {'w0 est':>8} {'err max %':>9} {'rms tip [rad]':>13}")
    for r in rows:
        rms = r["rms_tip_error_after_update_rad"]
        print(f"{r['tip_mass_kg']:8.4f} {r['delta_s']:9.2f} {r['omega0_true']:8.3f} "
              f"{r['omega0_mean'] if r['omega0_mean'] is not None else float('nan'):8.3f} "
              f"{r['error_pct_max'] if r['error_pct_max'] is not None else float('nan'):9.3f} "
              f"{rms if rms is not None else float('nan'):13.2e}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the flexarm server")
    parser.add_argument("--out", default=None, help="write the table as CSV here")
    args = parser.parse_args(argv)

    with httpx.Client(base_url=args.url, timeout=30) as client:
        health = client.get("/api/health").json()
        print(f"server at {args.url}: {health['status']}, loop {health['scheduler']}")
        rows = []
        for tip_mass, delta in itertools.product(TIP_MASSES_KG, DELTAS_S):
            rows.append(summarise(tip_mass, delta, run_batch(client, tip_mass, delta)))
            print(f"  m = {tip_mass} kg, Delta = {delta} s: done", file=sys.stderr)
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

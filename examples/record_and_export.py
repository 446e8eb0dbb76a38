"""Record a run on a flexarm server and take it home as arrays, MATLAB and MCAP files.

Starts the payload-change scenario (the tip mass changes mid-run and the estimator
re-identifies omega0), waits for it with a progress bar, reads the record as numpy arrays,
prints what the estimator found, and downloads the run as .mat (MATLAB, docs/matlab.md)
and .mcap (Foxglove, PlotJuggler). Start a server first:

    flexarm serve &
    python examples/record_and_export.py --url http://127.0.0.1:8000 --out-dir runs/

The operator token, if the server has one, is read from FLEXARM_OPERATOR_TOKEN or --token-file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from server.client import Lab, LabError


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the server (default %(default)s)")
    parser.add_argument("--token-file", type=Path, default=None, help="file holding the operator token")
    parser.add_argument("--scenario", default="payload-change", help="scenario preset (default %(default)s)")
    parser.add_argument("--duration", type=float, default=None, help="run length in s (default: the scenario's)")
    parser.add_argument("--mode", choices=("fast", "realtime"), default="fast",
                        help="fast: as quick as the machine allows; realtime: paced to the clock")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    parser.add_argument("--out-dir", type=Path, default=Path("."), help="where the .mat and .mcap go")
    return parser.parse_args(argv)


def describe(record: dict, data: dict[str, np.ndarray]) -> None:
    """Print the identifications and how well the tip followed its reference."""
    summary = record["summary"] or {}
    print(f"run {record['id']}: {record['status']}, {data['t'].size} samples, "
          f"Ts = {record['sample_time'] * 1e3:g} ms")
    for ident in summary.get("identifications", []):
        estimate = ident.get("omega0_estimate")
        truth = (ident.get("simulation_only") or {}).get("omega0_true")  # simulated arm only
        found = f"{estimate:.3f} rad/s" if estimate is not None else f"none ({ident.get('failure')})"
        versus = f" (true {truth:.3f})" if truth is not None else ""
        print(f"  identification from {ident['t_start']:.3f} s ({ident['reason']}): omega0 estimate {found}{versus}")
    tip = data["theta_t_true"] if np.isfinite(data["theta_t_true"]).all() else data["theta_t"]
    error = tip - data["theta_t_ref"]
    print(f"  rms tip error {np.sqrt(np.mean(error**2)):.4g} rad, max |u| {np.max(np.abs(data['u'])):.3g} V")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    try:
        with Lab(args.url, token_file=args.token_file) as lab:
            run_id = lab.start(args.scenario, mode=args.mode, duration_s=args.duration, seed=args.seed)
            record = lab.wait(run_id)
            data = lab.data(run_id)
            describe(record, data)
            for suffix in (".mat", ".mcap"):
                path = lab.download(run_id, args.out_dir / f"{run_id}{suffix}")
                print(f"  wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    except LabError as exc:
        print(f"record_and_export: the server said {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

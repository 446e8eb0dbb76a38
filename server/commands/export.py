"""``flexarm export``: a recorded run as MCAP (Foxglove, PlotJuggler), MATLAB .mat or CSV."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

FORMATS = ("mcap", "mat", "csv")
DATA_DIR_ENV = "FLEXARM_DATA_DIR"  # the server's setting (server/settings.py: env prefix FLEXARM_)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "export", help="write a recorded run as MCAP, MATLAB .mat or CSV",
        description="Write a recorded run (an id under --data-dir, or a run directory) as MCAP for "
                    "Foxglove and PlotJuggler, as a MATLAB .mat file, or as CSV. What the files hold: "
                    "docs/records.md.",
    )
    p.add_argument("run", metavar="RUN_ID_OR_DIR", help="a run id (e.g. 20240131T120000-1a2b3c) or a run's directory")
    p.add_argument("--format", choices=FORMATS, required=True, help="mcap, mat or csv")
    p.add_argument("--out", type=Path, default=None, help="output file (default: <run id>.<format> here)")
    p.add_argument("--data-dir", type=Path, default=None,
                   help="where `flexarm serve` records runs (default: FLEXARM_DATA_DIR or the user data dir)")
    p.set_defaults(func=run)


def _run_dir(run: str, data_dir: Path | None) -> Path:
    """The record directory for ``run``; ValueError naming what is wrong."""
    from server.records.paths import PathEscapeError, run_path
    from server.records.store import SAMPLES

    given = Path(run)
    if given.is_dir():
        if not (given / "metadata.json").is_file() or not (given / SAMPLES).is_file():
            raise ValueError(f"{run}: not a run directory (needs metadata.json and {SAMPLES})")
        return given
    given_dir = data_dir is not None
    if data_dir is None:
        from server.settings import default_data_dir

        data_dir = Path(os.environ[DATA_DIR_ENV]) if os.environ.get(DATA_DIR_ENV) else default_data_dir()
    try:
        directory = run_path(data_dir / "runs", run, "metadata.json", SAMPLES)
    except PathEscapeError as exc:
        raise ValueError(f"{run}: neither a directory nor a run id ({exc})") from None
    if not (directory / "metadata.json").is_file():
        raise ValueError(f"no run {run} in {data_dir / 'runs'}" + ("" if given_dir else _where_hint()))
    return directory


def _where_hint() -> str:
    """Where else the run may be: the server records under its own data directory."""
    source = f"from {DATA_DIR_ENV}" if os.environ.get(DATA_DIR_ENV) else "the default user data directory"
    return (f" ({source}). The server records under its own data directory, which may"
            f" differ: `flexarm serve` prints it at start (\"runs recorded in DIR\"), set by its --data-dir or"
            f" {DATA_DIR_ENV}; pass the same one: flexarm export RUN_ID --format FMT --data-dir DIR")


def run(args: argparse.Namespace) -> int:
    from server.records.export_csv import export_csv
    from server.records.export_mat import export_mat
    from server.records.export_mcap import export_mcap

    try:
        directory = _run_dir(args.run, args.data_dir)
    except ValueError as exc:
        print(f"flexarm export: {exc}", file=sys.stderr)
        return 2
    out: Path = args.out or Path(f"{directory.name}.{args.format}")
    writers = {"mcap": export_mcap, "mat": export_mat, "csv": export_csv}
    try:
        writers[args.format](directory, out)
    except OSError as exc:
        print(f"flexarm export: {exc}", file=sys.stderr)
        return 1
    print(f"flexarm export: wrote {out}", file=sys.stderr)
    return 0

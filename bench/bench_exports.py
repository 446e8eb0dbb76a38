"""Export time and peak memory of a long record, per format.

Writes a synthetic record (``--hours`` at ``--sample-time``; default 1 h at 0.5 ms = 7.2M rows,
633 MB of samples) straight to samples.f64, then exports it in a fresh interpreter per format
and reports the wall time and the peak RSS above the interpreter's RSS just before the export
(VmHWM reset through /proc/self/clear_refs; Linux only):

- ``store-csv``: today's ``RunStore.csv`` (what GET /api/runs/{id}/data.csv serves), written to a file;
- ``csv``: ``flexarm export --format csv`` (streamed, server.records.export_csv);
- ``mcap``: ``flexarm export --format mcap``;
- ``mat``: ``flexarm export --format mat``.

    PYTHONPATH=$PWD python bench/bench_exports.py                 # 1 h at 0.5 ms
    PYTHONPATH=$PWD python bench/bench_exports.py --hours 0.1 --formats mcap mat
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexarm_core import COLUMNS  # noqa: E402
from tests.server.synthetic_record import write_synthetic_record  # noqa: E402

RUN_ID = "20240131T120000-0b0e0c"
_CHILD = """
import sys, time
from pathlib import Path
def status(key):
    return int(next(l for l in open("/proc/self/status") if l.startswith(key + ":")).split()[1])
fmt, run_dir, out = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
if fmt == "store-csv":
    from server.records.store import RunStore
    store = RunStore(run_dir.parent.parent)
    job = lambda: out.write_text(store.csv(run_dir.name))
else:
    from server.records import export_csv, export_mat, export_mcap
    job = lambda: {"csv": export_csv.export_csv, "mat": export_mat.export_mat,
                   "mcap": export_mcap.export_mcap}[fmt](run_dir, out)
before = status("VmRSS")
open("/proc/self/clear_refs", "w").write("5")
t0 = time.perf_counter()
job()
print(time.perf_counter() - t0, status("VmHWM") - before)
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--sample-time", type=float, default=5e-4)
    parser.add_argument("--formats", nargs="+", default=["store-csv", "csv", "mcap", "mat"],
                        choices=["store-csv", "csv", "mcap", "mat"])
    parser.add_argument("--dir", type=Path, default=None, help="scratch directory (default: a temp dir)")
    args = parser.parse_args()
    rows = round(args.hours * 3600 / args.sample_time)
    with tempfile.TemporaryDirectory(dir=args.dir) as scratch:
        run_dir = Path(scratch) / "runs" / RUN_ID
        write_synthetic_record(run_dir, rows, sample_time=args.sample_time, block=200_000)
        size = (run_dir / "samples.f64").stat().st_size
        print(f"record: {rows} rows x {len(COLUMNS)} columns, {size / 1e6:.0f} MB of samples "
              f"({args.hours:g} h at Ts = {args.sample_time * 1e3:g} ms); load average {os.getloadavg()[0]:.1f}")
        print(f"{'format':<10} {'time [s]':>9} {'peak RSS [MB]':>14} {'file [MB]':>10}")
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        for fmt in args.formats:
            out = Path(scratch) / f"out.{fmt}"
            t0 = time.perf_counter()
            done = subprocess.run([sys.executable, "-c", _CHILD, fmt, str(run_dir), str(out)], env=env,
                                  capture_output=True, text=True, check=False)
            if done.returncode != 0:
                print(f"{fmt:<10} failed after {time.perf_counter() - t0:.0f} s: {done.stderr.strip()[-300:]}")
                continue
            seconds, peak_kib = done.stdout.split()
            print(f"{fmt:<10} {float(seconds):>9.1f} {int(peak_kib) / 1024:>14.1f} {out.stat().st_size / 1e6:>10.0f}",
                  flush=True)
            out.unlink()
    return 0


if __name__ == "__main__":
    sys.exit(main())

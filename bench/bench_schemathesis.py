"""The suite's schemathesis run bounded by time (``--max-time 100``) and by work, in one run.

    python bench/bench_schemathesis.py [--max-time 100]

Starts one `flexarm serve` per variant (as tests/server/test_schemathesis_all.py does) and runs
``st run <url>/openapi.json -c all`` with all four phases, ``-n 10`` and ``--seed 12``: once with
``--max-time`` (fuzzing and stateful testing repeat until it is spent) and once without (each
phase once: the test's fixed amount of work). Prints, per variant, the wall time, the cases sent
and the CPU seconds of the `st` process, the server and its loop, with the load average: the CPU
figure is the work, which the machine's load does not change; the wall time is what the load gives.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(HERE))

from tests.server.serverproc import ServerProcess  # noqa: E402

CONFIG = HERE / "tests" / "server" / "schemathesis.toml"
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid`` so far (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def run_variant(extra: list[str]) -> dict[str, float]:
    """One `st run` against a fresh server; wall s, cases, CPU s of st / server / loop."""
    with tempfile.TemporaryDirectory() as tmp:
        server = ServerProcess(Path(tmp) / "data", FLEXARM_JOB_MAX_SAMPLES="20000", FLEXARM_SPIN_S="0",
                               FLEXARM_RT_PRIORITY="0")
        try:
            server0, loop0 = _cpu_s(server.pid), _cpu_s(server.loop_pid)
            children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cmd = [sys.executable, "-m", "schemathesis.cli", "--config-file", str(CONFIG), "run",
                   f"{server.url}/openapi.json", "-c", "all", "--phases", "examples,coverage,fuzzing,stateful",
                   "-n", "10", "--seed", "12", "--no-color", *extra]
            start = time.monotonic()
            result = subprocess.run(cmd, cwd=tmp, env={**os.environ, "PYTHONPATH": str(HERE)},
                                    capture_output=True, text=True, check=False)
            wall = time.monotonic() - start
            children = resource.getrusage(resource.RUSAGE_CHILDREN)
            counts = re.search(r"(\d+) generated, (\d+) passed", result.stdout)
            return {"wall_s": wall, "cases": float(counts[1]) if counts else float("nan"),
                    "st_cpu_s": (children.ru_utime + children.ru_stime) - (children0.ru_utime + children0.ru_stime),
                    "server_cpu_s": _cpu_s(server.pid) - server0, "loop_cpu_s": _cpu_s(server.loop_pid) - loop0,
                    "rc": float(result.returncode)}
        finally:
            server.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-time", type=int, default=100, help="the time bound compared against (s, >= 1)")
    args = parser.parse_args()
    if args.max_time < 1:
        parser.error(f"--max-time {args.max_time} is below 1 s")
    rows = [(f"--max-time {args.max_time}", run_variant(["--max-time", str(args.max_time)])),
            ("fixed work", run_variant([]))]
    print(f"load average {os.getloadavg()[0]:.1f} (1 min) at the end")
    print(f"{'variant':16s} {'wall s':>7s} {'cases':>6s} {'st CPU s':>9s} {'server CPU s':>13s} {'loop CPU s':>11s} rc")
    for name, row in rows:
        print(f"{name:16s} {row['wall_s']:7.1f} {row['cases']:6.0f} {row['st_cpu_s']:9.1f} "
              f"{row['server_cpu_s']:13.1f} {row['loop_cpu_s']:11.1f} {row['rc']:.0f}")
    timed, fixed = rows[0][1], rows[1][1]
    print(f"fixed work / time bound: wall {fixed['wall_s'] / timed['wall_s']:.2f}, "
          f"cases {fixed['cases'] / timed['cases']:.2f}")


if __name__ == "__main__":
    main()

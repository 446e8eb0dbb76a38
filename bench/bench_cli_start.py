"""How long does ``flexarm --help`` take, against a bare ``python -c pass`` in the same run?

Both run as fresh processes, interleaved, best and median of ``--repeats``. The difference is
what the CLI itself costs: its imports (argparse, the parameter definitions its ``--set``
help lists) and building the parser; the core (numpy, scipy, the run) is imported only by the
command that runs. Prints a markdown table.

    python bench/bench_cli_start.py [--repeats 20]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def flexarm_command() -> tuple[list[str], str]:
    """The installed ``flexarm`` console script of this interpreter, or ``python -m server.cli`` without one."""
    script = Path(sysconfig.get_path("scripts")) / "flexarm"
    if script.is_file():
        return [str(script), "--help"], "flexarm --help"
    return [sys.executable, "-m", "server.cli", "--help"], "python -m server.cli --help"


def run_s(command: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall, CPU: user + system) seconds of one run of ``command``; the CPU time barely depends on the
    other work on the machine, the wall time does."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(command, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    # this checkout's code, whatever is installed (as the tests run it)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    # an installed package has its bytecode compiled; the warm-up run below writes it for this checkout
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    cli, cli_name = flexarm_command()
    bare = [sys.executable, "-c", "pass"]
    run_s(cli, env)  # warm the file cache and the bytecode
    times: dict[str, list[tuple[float, float]]] = {cli_name: [], "python -c pass": []}
    for _ in range(args.repeats):
        times[cli_name].append(run_s(cli, env))
        times["python -c pass"].append(run_s(bare, env))
    best = {k: min(w for w, _ in v) for k, v in times.items()}
    cpu = {k: min(c for _, c in v) for k, v in times.items()}
    print(f"python {sys.version.split()[0]}, {args.repeats} runs each, interleaved, bytecode cached; "
          f"load average {os.getloadavg()[0]:.1f} (other work on the machine slows both)")  # fmt: skip
    print()
    print("| command | wall, best | wall, median | CPU, best |")
    print("| --- | --- | --- | --- |")
    for name, values in times.items():
        median = statistics.median(w for w, _ in values)
        print(f"| `{name}` | {best[name] * 1e3:.0f} ms | {median * 1e3:.0f} ms | {cpu[name] * 1e3:.0f} ms |")
    extra, extra_cpu = best[cli_name] - best["python -c pass"], cpu[cli_name] - cpu["python -c pass"]
    print(f"| the CLI's own cost (best minus best) | {extra * 1e3:.0f} ms | | {extra_cpu * 1e3:.0f} ms |")


if __name__ == "__main__":
    main()

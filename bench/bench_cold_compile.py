"""What a cold numba cache costs: each compiled kernel's import and a first single run, against another tree.

Runs in fresh processes of two trees, interleaved round by round (so both see the same load): this
tree and ``--before`` (for example ``git archive ed853ed | tar -x -C /tmp/before``). Each
measurement gets a fresh, empty ``NUMBA_CACHE_DIR``, so numba compiles everything it needs: the
import of each kernel module alone (what it compiles there), then the first ``simulate`` of a
0.1 s default run (what a first ``flexarm run`` in a fresh clone compiles). CPU seconds of the
process (compiling is single-threaded; CPU time is what other load does not inflate as much as wall
time), one BLAS thread, as the CLI runs. Prints a markdown table with the ratio this / before.

    python bench/bench_cold_compile.py --before /tmp/before [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

CHILD = r"""
import sys, time
c = time.process_time()
import numba  # noqa: F401
c0 = time.process_time()
what = sys.argv[1]
if what == "simulate":
    from flexarm_core import Config, apply_overrides, simulate
    simulate(apply_overrides(Config(), {"run.duration": 0.1}), seed=0)
else:
    import importlib
    importlib.import_module(what)
print(time.process_time() - c0)
"""

CASES = {
    "import arm.plant_kernel": "flexarm_core.arm.plant_kernel",
    "import identify.fit_kernel": "flexarm_core.identify.fit_kernel",
    "import identify.monitor_kernel": "flexarm_core.identify.monitor_kernel",
    "import supervise.loss_kernel": "flexarm_core.supervise.loss_kernel",
    "first simulate (0.1 s default run)": "simulate",
}


def _cold(tree: Path, what: str) -> float:
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
        out = subprocess.run([sys.executable, "-c", CHILD, what], env=env, cwd=tree, capture_output=True, text=True,
                             check=True)  # fmt: skip
    return float(out.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True, help="the other tree (a git archive)")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    trees = {"this": HERE, "before": args.before.resolve()}
    seen: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.rounds):
        for label, what in CASES.items():
            for name, tree in trees.items():
                seen.setdefault((label, name), []).append(_cold(tree, what))
    print(f"cold numba cache, CPU s, median of {args.rounds} (load {os.getloadavg()[0]:.1f} at the end)\n")
    print("| measurement | before | this | this / before |")
    print("| --- | --- | --- | --- |")
    for label in CASES:
        before, this = (statistics.median(seen[(label, n)]) for n in ("before", "this"))
        print(f"| {label} | {before:.2f} | {this:.2f} | {this / before:.2f} |")


if __name__ == "__main__":
    main()

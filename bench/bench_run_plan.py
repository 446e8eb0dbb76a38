"""What the run plan costs against the module caches it replaced: a period, a run's set-up, a paper-exp1 run.

Runs the same measurement in fresh processes of two trees, interleaved round by round (so both see
the same load): this tree, and ``--before``, a tree of the core that kept its tables and lru_caches
in module state (for example ``git archive 5d92fe4 | tar -x -C /tmp/before``). Each process
measures, on the product's defaults (every default mechanism on, the noise-voltage limit too):
the median cost of one period (``RunSession.step``, recording included, t = 0.3-0.7 s); the set-up
of a run (``RunSession(...)``) the first time in the process and again (the old tree's caches are
then warm; the plan is prepared anew: nothing is kept), and on a plan prepared beforehand (what the
loop process pays at a Start; the old tree: on its warm caches); and a whole paper-exp1 run (its steps and
``result()``), first and second in the process; one BLAS thread, as the CLI runs. Prints a markdown
table with the ratio new / before.

    python bench/bench_run_plan.py --before /tmp/before [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, time
from flexarm_core import Config, RunSession, scenario_config

def setup():
    t0 = time.perf_counter(); s = RunSession(Config(), seed=0); return time.perf_counter() - t0, s

def paper():
    config = scenario_config("paper-exp1")
    t0 = time.perf_counter()
    s = RunSession(config, seed=1)
    for _ in range(round(config.run.duration / config.run.sample_time)):
        s.step()
    s.result()
    return time.perf_counter() - t0

out = {}
out["setup_first_ms"], s = setup()
out["setup_again_ms"], _ = setup()
try:  # the loop process's Start: the run on a plan prepared elsewhere (before: on the caches, warm)
    from flexarm_core.control.plan import prepare_run
    plan = prepare_run(Config())
    t0 = time.perf_counter(); RunSession(Config(), seed=0, plan=plan); out["setup_given_ms"] = time.perf_counter() - t0
except ImportError:
    t0 = time.perf_counter(); RunSession(Config(), seed=0); out["setup_given_ms"] = time.perf_counter() - t0
out["setup_given_ms"] *= 1e3
for _ in range(150):
    s.step()
costs = []
for _ in range(200):
    t0 = time.perf_counter(); s.step(); costs.append(time.perf_counter() - t0)
costs.sort()
out["period_us"] = costs[len(costs) // 2] * 1e6
out["paper_first_s"] = paper()
out["paper_again_s"] = paper()
out["setup_first_ms"] *= 1e3
out["setup_again_ms"] *= 1e3
print(json.dumps(out))
"""

ROWS = (("period_us", "one period, defaults (RunSession.step, median) [us]"),
        ("setup_first_ms", "run set-up, first in the process [ms]"),
        ("setup_again_ms", "run set-up, again in the process [ms]"),
        ("setup_given_ms", "run set-up on a prepared plan (before: on warm caches), the loop's Start [ms]"),
        ("paper_first_s", "paper-exp1 run, first in the process [s]"),
        ("paper_again_s", "paper-exp1 run, again in the process [s]"))


def _measure(tree: Path) -> dict[str, float]:
    # one BLAS thread, as the flexarm CLI and server run (server/cli.py): with more, each of scipy's expm
    # calls costs 25-55 ms on the loaded 2-core machine instead of 0.2 ms
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", CHILD], cwd=tree, env=env, check=True, capture_output=True,
                          text=True)
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", type=Path, required=True, help="a tree of the core with the module caches")
    ap.add_argument("--rounds", type=int, default=5, help="fresh processes per tree, interleaved")
    args = ap.parse_args()
    trees = {"before": args.before.resolve(), "plan": HERE}
    samples: dict[str, list[dict[str, float]]] = {k: [] for k in trees}
    for _ in range(args.rounds):
        for name, tree in trees.items():
            samples[name].append(_measure(tree))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{platform.machine()}, Python {platform.python_version()}; median of {args.rounds} processes per tree,"
          f" interleaved; load average {load:.1f} at the end\n")
    print(f"| figure | before ({args.before}) | run plan (this tree) | plan / before |")
    print("|---|---|---|---|")
    for key, label in ROWS:
        before = statistics.median(s[key] for s in samples["before"])
        plan = statistics.median(s[key] for s in samples["plan"])
        print(f"| {label} | {before:.4g} | {plan:.4g} | {plan / before:.2f} |")


if __name__ == "__main__":
    main()

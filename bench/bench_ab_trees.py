"""The single run and the batch engine of two source trees, interleaved in one run: is one slower?

    git archive <commit> | tar -x -C /tmp/base     # the tree to compare against
    python bench/bench_ab_trees.py --base /tmp/base [--rounds 3] [--no-sweep]

Each round runs, for the base tree and then this one (each in its own subprocess with
PYTHONPATH set to the tree): one period of the default run (``RunSession.step`` on
``Config()``, recording included; median over 15 chunks of 100 periods, thread CPU time, so
other processes' load counts less than in wall time), a whole paper-exp1 run (``RunSession``
steps and ``result()``, thread CPU time, the median of seeds 2-11 after two warm-up runs) and
``flexarm sweep --omega0 8:30:12 --seeds 84 --method algebraic --set run.duration=2 --workers 2``
(1,008 runs of 2 s, wall time), and the batch engine on 64 members of paper-exp1 (2 s, tip masses
5-257 g, half of them svf-ls; thread CPU, the median of 3). It prints each figure per round with
the load average, and the median ratio this/base.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

PROBE = r"""
import statistics, sys, time
from flexarm_core import Config, RunSession, scenario_config  # the public names: every tree's layout has them
if sys.argv[1] == "period":
    s = RunSession(Config(), seed=1)
    for _ in range(300):
        s.step()
    per = []
    for _ in range(15):
        t0 = time.thread_time()
        for _ in range(100):
            s.step()
        per.append((time.thread_time() - t0) / 100 * 1e6)
    print(statistics.median(per))
elif sys.argv[1] == "batch":
    from flexarm_core import apply_overrides
    from flexarm_core.batch import run_batch
    base = apply_overrides(scenario_config("paper-exp1"), {"run.duration": 2.0})
    configs = [apply_overrides(base, {"plant.tip_mass": 0.005 + 0.004 * i,
                                      "estimator.method": "algebraic" if i % 2 else "svf-ls"}) for i in range(64)]
    runs = []
    for _ in range(3):
        t0 = time.thread_time()
        run_batch(configs, list(range(64)))
        runs.append(time.thread_time() - t0)
    print(statistics.median(runs))
else:
    cfg = scenario_config("paper-exp1")
    runs = []
    for seed in range(12):
        s = RunSession(cfg, seed=seed)
        t0 = time.thread_time()
        for _ in range(round(cfg.run.duration / cfg.run.sample_time)):
            s.step()
        s.result()
        runs.append(time.thread_time() - t0)
    print(statistics.median(runs[2:]))
"""
SWEEP = ["-m", "server.cli", "sweep", "--omega0", "8:30:12", "--seeds", "84", "--method", "algebraic",
         "--set", "run.duration=2", "--workers", "2"]  # fmt: skip


def _env(tree: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(tree)}


def _probe(tree: Path, what: str) -> float:
    out = subprocess.run([sys.executable, "-c", PROBE, what], cwd=tree, env=_env(tree), check=True,
                         capture_output=True, text=True)  # fmt: skip
    return float(out.stdout.strip().splitlines()[-1])


def _sweep(tree: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *SWEEP], cwd=tree, env=_env(tree), check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", type=Path, required=True, help="the source tree to compare against")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-sweep", action="store_true", help="only the single run's figures")
    args = ap.parse_args()
    trees = {"base": args.base.resolve(), "this": HERE}
    keys = ("period_us", "paper_s", "batch_s", "sweep_s")
    figures: dict[str, dict[str, list[float]]] = {k: {key: [] for key in keys} for k in trees}
    print("| round | tree | period [us] | paper-exp1 [ms CPU] | batch of 64 [s CPU] | sweep [s] | load |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in range(1, args.rounds + 1):
        for name, tree in trees.items():
            f = figures[name]
            f["period_us"].append(_probe(tree, "period"))
            f["paper_s"].append(_probe(tree, "paper"))
            f["batch_s"].append(_probe(tree, "batch"))
            f["sweep_s"].append(math.nan if args.no_sweep else _sweep(tree))
            load = os.getloadavg()[0]
            print(f"| {r} | {name} | {f['period_us'][-1]:.1f} | {1e3 * f['paper_s'][-1]:.1f} | {f['batch_s'][-1]:.2f} "
                  f"| {f['sweep_s'][-1]:.1f} | {load:.1f} |")  # fmt: skip
    print()
    for key in keys:
        a, b = statistics.median(figures["base"][key]), statistics.median(figures["this"][key])
        print(f"{key}: base {a:.4g}, this {b:.4g}, this/base {b / a:.2f} (medians over {args.rounds} rounds)")


if __name__ == "__main__":
    main()

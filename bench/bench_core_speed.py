"""How cheap is one control period, and how much faster than real time is a run: three cores, interleaved.

Runs, in rounds, each core in its own subprocess (PYTHONPATH set to its tree, one BLAS thread as the
CLI runs): ``--base`` (default 140ba3e, the core before the trust work), ``--main`` (default the
``main`` branch) and this checkout. The two commits are extracted with ``git archive`` into
``--trees`` (once). Per round and core:

- one period of the default run (``RunSession(Config())``, every default mechanism on, recording
  included): thread CPU time of ``RunSession.step`` over a whole run, in chunks of 100 periods; the
  median chunk and the mean over the run;
- a paper-exp1 run (``RunSession`` built, stepped for 2 s, ``result()``), thread CPU time, the median of
  seeds 2-11 after two warm-up runs;
- the period without the plant's share: the default run again on the simulated arm's recorded samples
  (read back by a backend that only indexes a list, so the controller, the detector and the recorder
  see the same samples and run the same branches), median chunk;

and, for this checkout only, the same paper-exp1 loop with the plant integrated by scipy's solve_ivp
(bench/ivp_arm.py). It prints each figure per round with the load average, then the medians over the
rounds against the goals (ok / MISSED): this core's period no slower than the base's, its paper-exp1
at least as fast as the base's and at least 20x the solve_ivp plant's. The machine may be shared:
only figures of the same run compare.

    python bench/bench_core_speed.py [--rounds 5] [--base 140ba3e] [--main main]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

PROBE = r"""
import json, statistics, sys, time
sys.path.insert(0, sys.argv[2])
import numpy as np
from flexarm_core import Config, RunSession, scenario_config  # the public names: every tree's layout has them
out = {}
cfg = Config()
n = round(cfg.run.duration / cfg.run.sample_time)
chunks, means = [], []
for seed in range(4):
    s = RunSession(cfg, seed=seed)
    total = 0.0
    for _ in range(n // 100):
        t0 = time.thread_time()
        for _ in range(100):
            s.step()
        dt = time.thread_time() - t0
        total += dt
        chunks.append(dt / 100 * 1e6)
    if seed:  # the first run warms up
        means.append(total / (n // 100 * 100) * 1e6)
out["period_median_us"] = statistics.median(chunks[n // 100:])
out["period_mean_us"] = statistics.median(means)


class Recorded:  # the simulated arm's samples of a run, recorded, then read back (no plant)

    name = "recorded"

    def __init__(self, arm=None, samples=None):
        self.arm, self.samples, self.k = arm, samples if samples is not None else [], 0

    def read(self):
        if self.arm is None:
            return self.samples[self.k][0]
        self.samples.append((self.arm.read(), self.arm.truth()))
        return self.samples[-1][0]

    def truth(self):
        if self.arm is None:
            return self.samples[self.k][1]
        return self.samples[-1][1] if self.samples else self.arm.truth()

    def write(self, u):
        if self.arm is None:
            self.k += 1
        else:
            self.arm.write(u)

    def close(self):
        pass

    def set_tip_mass(self, tip_mass):
        pass


from flexarm_core import SimulatedArm
replay = []
for seed in range(4):
    rec = Recorded(SimulatedArm(cfg, np.random.default_rng(seed)))
    s = RunSession(cfg, seed=seed, backend=rec)
    for _ in range(n):
        s.step()
    s = RunSession(cfg, seed=seed, backend=Recorded(samples=rec.samples))
    for _ in range(n // 100):
        t0 = time.thread_time()
        for _ in range(100):
            s.step()
        replay.append((time.thread_time() - t0) / 100 * 1e6)
out["no_plant_median_us"] = statistics.median(replay[n // 100:])
paper = scenario_config("paper-exp1")
m = round(paper.run.duration / paper.run.sample_time)
runs = []
for seed in range(12):
    t0 = time.thread_time()
    s = RunSession(paper, seed=seed)
    for _ in range(m):
        s.step()
    s.result()
    runs.append(time.thread_time() - t0)
out["paper_ms"] = statistics.median(runs[2:]) * 1e3
if sys.argv[1] == "ivp":
    from ivp_arm import IvpArm
    ivp = []
    for seed in range(3):
        t0 = time.thread_time()
        s = RunSession(paper, seed=seed, backend=IvpArm(paper, np.random.default_rng(seed)))
        for _ in range(m):
            s.step()
        s.result()
        ivp.append(time.thread_time() - t0)
    out["ivp_ms"] = statistics.median(ivp) * 1e3
print(json.dumps(out))
"""


def _tree(commit: str, trees: Path) -> Path:
    """The tree of ``commit`` (its flexarm_core and bench/ivp_arm.py), extracted once."""
    sha = subprocess.run(["git", "rev-parse", "--short=12", commit], cwd=HERE, check=True, capture_output=True,
                         text=True).stdout.strip()  # fmt: skip
    target = trees / sha
    if not (target / "flexarm_core").is_dir():
        target.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "archive", sha, "flexarm_core"], cwd=HERE, check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(target)], input=archive.stdout, check=True)
    return target


def _probe(tree: Path, *, ivp: bool) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", PROBE, "ivp" if ivp else "core", str(HERE / "bench")], cwd=tree,
                         env=env, check=True, capture_output=True, text=True)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--base", default="140ba3e", help="the core to be no slower than (default 140ba3e)")
    ap.add_argument("--main", default="main", help="today's core (default the main branch)")
    ap.add_argument("--trees", type=Path, default=Path("/tmp/flexarm-bench-trees"), help="where commits go")
    args = ap.parse_args()
    trees = {"base": _tree(args.base, args.trees), "main": _tree(args.main, args.trees), "this": HERE}
    keys = ("period_median_us", "period_mean_us", "paper_ms", "no_plant_median_us", "ivp_ms")
    figures: dict[str, dict[str, list[float]]] = {name: {k: [] for k in keys} for name in trees}
    print(f"base = {args.base}, main = {args.main}, this = {HERE}; python {sys.version.split()[0]}, thread CPU time")
    print()
    print("| round | core | period, median chunk [us] | period, mean over a run [us] | paper-exp1 [ms] "
          "| period without the plant [us] | load |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in range(1, args.rounds + 1):
        for name, tree in trees.items():
            got = _probe(tree, ivp=name == "this")
            for k in keys:
                figures[name][k].append(got.get(k, float("nan")))
            print(f"| {r} | {name} | {got['period_median_us']:.1f} | {got['period_mean_us']:.1f} | "
                  f"{got['paper_ms']:.1f} | {got['no_plant_median_us']:.1f} | {os.getloadavg()[0]:.1f} |",
                  flush=True)  # fmt: skip
    med = {name: {k: statistics.median(v) for k, v in f.items()} for name, f in figures.items()}
    print()
    print(f"Medians over {args.rounds} rounds:")
    print()
    print("| figure | base | main | this | this/base | this/main |")
    print("| --- | --- | --- | --- | --- | --- |")
    for k in keys[:4]:
        b, m, t = med["base"][k], med["main"][k], med["this"][k]
        print(f"| {k} | {b:.2f} | {m:.2f} | {t:.2f} | {t / b:.2f} | {t / m:.2f} |")
    this = med["this"]
    print(f"| solve_ivp plant, paper-exp1 [ms] | | | {this['ivp_ms']:.0f} | | |")
    print()
    goals = [
        ("one period (median chunk) no slower than base", this["period_median_us"] <= med["base"]["period_median_us"]),
        ("one period (mean over a run) no slower than base", this["period_mean_us"] <= med["base"]["period_mean_us"]),
        ("paper-exp1 at least as fast as base", this["paper_ms"] <= med["base"]["paper_ms"]),
        (f"paper-exp1 at least 20x the solve_ivp plant ({this['ivp_ms'] / this['paper_ms']:.0f}x)",
         this["ivp_ms"] >= 20.0 * this["paper_ms"]),
    ]  # fmt: skip
    for text, ok in goals:
        print(f"- {'ok' if ok else 'MISSED'}: {text}")


if __name__ == "__main__":
    main()

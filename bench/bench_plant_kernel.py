"""The arm's sample step: plain Python floats against the numba-compiled kernel, one arm and a batch.

Replays the voltages of the default run (``simulate(Config(), seed=0)``, 3000 samples: rest, the
move, stick/slip at the reversals) through

- ``python``: the step in CPython floats (bench/python_plant.py, the step before it was compiled);
- ``ArmPlant``: the compiled step as the single run calls it (flexarm_core.arm.plant);
- ``ArmBatch``: ``--batch`` members (the default arm and tip masses around it) stepped by the compiled
  loop over members, per member-sample;

as thread CPU time per sample, the median of ``--rounds`` rounds, with the ratio to ``python``, and
checks that the three give the same bits. Then the first-call cost of the kernel in fresh processes
(wall clock): importing flexarm_core.arm.plant (numpy, scipy), ``import numba``, the first ``ArmPlant``
(the kernel's import: its compiled code loaded, or compiled and cached) and its first step, with the
cache cold (an empty NUMBA_CACHE_DIR: compiled there) and warm (the cache just written). The machine
may be shared: only figures of the same run compare.

    python bench/bench_plant_kernel.py [--rounds 5] [--batch 1000]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

from bench.python_plant import PythonArmPlant  # noqa: E402
from flexarm_core import Config, simulate  # noqa: E402
from flexarm_core.arm.plant import ArmBatch, ArmPlant  # noqa: E402

FIRST_CALL = r"""
import json, sys, time
t0 = time.perf_counter()
from flexarm_core.config.params import PlantParams
from flexarm_core.arm.plant import ArmPlant
t1 = time.perf_counter()
import numba
t2 = time.perf_counter()
arm = ArmPlant(PlantParams(), sample_time=0.002)  # imports the kernel: loads (or compiles) its code
t3 = time.perf_counter()
arm.step(1.0)
t4 = time.perf_counter()
print(json.dumps({"plant": t1 - t0, "numba": t2 - t1, "arm": t3 - t2, "step": t4 - t3}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="rounds of each figure (the median is printed); 1-100")
    ap.add_argument("--batch", type=int, default=1000, help="members of the batch; 1-100000")
    args = ap.parse_args()
    if not 1 <= args.rounds <= 100 or not 1 <= args.batch <= 100_000:
        ap.error(f"--rounds {args.rounds} (allowed 1-100) or --batch {args.batch} (allowed 1-100000) out of range")
    cfg = Config()
    u = [float(v) for v in simulate(cfg, seed=0).columns["u"]]
    h, n = cfg.run.sample_time, len(u)
    plants = [dataclasses.replace(cfg.plant, tip_mass=cfg.plant.tip_mass * (0.5 + k / args.batch))
              for k in range(args.batch)]  # fmt: skip
    ub = [np.array([v] * args.batch) for v in u]

    def replay(arm: PythonArmPlant | ArmPlant | ArmBatch, voltages: list[Any], samples: int) -> float:
        """Thread CPU time [us] per sample (member-sample for a batch) of stepping ``arm`` through ``voltages``."""
        step = arm.step
        t0 = time.thread_time()
        for v in voltages:
            step(v)
        return (time.thread_time() - t0) / samples * 1e6

    rows: dict[str, list[float]] = {"python": [], "ArmPlant": [], "ArmBatch": []}
    for _ in range(args.rounds):  # each arm built outside the timing (its tables: a matrix exponential and powers)
        rows["python"].append(replay(PythonArmPlant(cfg.plant, sample_time=h), u, n))
        rows["ArmPlant"].append(replay(ArmPlant(cfg.plant, sample_time=h), u, n))
        rows["ArmBatch"].append(replay(ArmBatch(plants, sample_time=h), ub, n * args.batch))
    arms = PythonArmPlant(cfg.plant, sample_time=h), ArmPlant(cfg.plant, sample_time=h)
    batch, single = ArmBatch(plants, sample_time=h), ArmPlant(plants[args.batch // 2], sample_time=h)
    for v, vb in zip(u, ub, strict=True):
        arms[0].step(v), arms[1].step(v), batch.step(vb), single.step(v)
    same = list(arms[0].x) == list(arms[1].x) and batch.x[:, args.batch // 2].tolist() == list(single.x)
    base = statistics.median(rows["python"])
    print(f"sample step, {n} samples of the default run, median of {args.rounds}; load {os.getloadavg()[0]:.2f}")
    print(f"{'step':<28}{'us/sample':>12}{'x python':>10}")
    for name, label in (("python", "python floats"), ("ArmPlant", "compiled, one arm"),
                        ("ArmBatch", f"compiled, batch of {args.batch}")):  # fmt: skip
        med = statistics.median(rows[name])
        print(f"{label:<28}{med:>12.3f}{base / med:>10.1f}")
    print(f"same bits (python, ArmPlant, a batch member): {same}")

    env = {**os.environ, "PYTHONPATH": str(HERE)}
    print(f"\n{'first call, fresh process [s]':<30}{'plant.py':>9}{'numba':>7}{'1st arm':>9}{'1st step':>10}")
    with tempfile.TemporaryDirectory() as cache:
        for label in ("cold cache (compiles)", "warm cache (loads)"):
            out = subprocess.run([sys.executable, "-c", FIRST_CALL], env={**env, "NUMBA_CACHE_DIR": cache},
                                 cwd=HERE, capture_output=True, text=True, check=True)  # fmt: skip
            f = json.loads(out.stdout.splitlines()[-1])
            print(f"{label:<30}{f['plant']:>9.3f}{f['numba']:>7.3f}{f['arm']:>9.3f}{f['step']:>10.6f}")


if __name__ == "__main__":
    main()

"""How cheap is one control period, and how much faster than real time is a run?

Compares flexarm_core's closed loop (exact-exponential plant) with the same
closed loop whose plant is integrated by scipy's solve_ivp (bench/ivp_arm.py),
in the same process and run. Prints a markdown table.

    python bench/bench_core_speed.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ivp_arm import IvpArm

from flexarm_core import RunSession, scenario_config
from flexarm_core.backend import SimulatedArm


def _run(scenario: str, seed: int, *, ivp: bool) -> tuple[float, RunSession]:
    config = scenario_config(scenario)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    backend = IvpArm(config, rng) if ivp else SimulatedArm(config, rng)
    session = RunSession(config, backend=backend, seed=seed)
    n = round(config.run.duration / config.run.sample_time)
    for _ in range(n):
        session.step()
    session.result()
    return time.perf_counter() - t0, session


def _per_step_us(repeats: int) -> dict[str, float]:
    """Median cost of the parts of one period, mid-motion (t = 0.3 .. 0.7 s of paper-exp1)."""
    config = scenario_config("paper-exp1")
    parts: dict[str, list[float]] = {"controller": [], "plant+sensors": [], "whole period": []}
    for seed in range(repeats):
        s = RunSession(config, seed=seed)
        for _ in range(150):
            s.step()
        arm, ctrl = s.backend, s.controller
        assert isinstance(arm, SimulatedArm)
        n = 200
        t0 = time.perf_counter()
        for _ in range(n):
            s.step()
        parts["whole period"].append((time.perf_counter() - t0) / n * 1e6)
        meas = arm.read()
        t0 = time.perf_counter()
        for _ in range(n):
            ctrl.step(meas)
        parts["controller"].append((time.perf_counter() - t0) / n * 1e6)
        t0 = time.perf_counter()
        for _ in range(n):
            arm.read()
            arm.write(0.5)
        parts["plant+sensors"].append((time.perf_counter() - t0) / n * 1e6)
    return {k: statistics.median(v) for k, v in parts.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()

    _run("paper-exp1", 0, ivp=False)  # warm-up (imports, first expm)
    duration = scenario_config("paper-exp1").run.duration
    core = [_run("paper-exp1", seed, ivp=False)[0] for seed in range(args.repeats)]
    ivp_runs = [_run("paper-exp1", seed, ivp=True) for seed in range(max(3, args.repeats // 5))]
    ivp = [t for t, _ in ivp_runs]
    _, core_session = _run("paper-exp1", 0, ivp=False)
    agree = np.max(
        np.abs(core_session.result().columns["theta_t_true"] - ivp_runs[0][1].result().columns["theta_t_true"])
    )
    steps = _per_step_us(args.repeats)
    budget_us = scenario_config("paper-exp1").run.sample_time * 1e6

    print(f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()}")
    print()
    print("| figure | flexarm_core | solve_ivp plant | ratio |")
    print("| --- | --- | --- | --- |")
    t_core, t_ivp = statistics.median(core), statistics.median(ivp)
    print(f"| paper-exp1 ({duration:g} s) wall time, median | {t_core * 1e3:.1f} ms | {t_ivp * 1e3:.0f} ms | "
          f"{t_ivp / t_core:.0f}x |")  # fmt: skip
    print(f"| real-time factor | {duration / t_core:.0f}x | {duration / t_ivp:.1f}x | |")
    print(f"| max tip difference between the two | {agree:.2e} rad | | |")
    print()
    print(f"| one period (Ts = {budget_us:.0f} us), median | us | share of Ts |")
    print("| --- | --- | --- |")
    for name, us in steps.items():
        print(f"| {name} | {us:.1f} | {us / budget_us:.2%} |")


if __name__ == "__main__":
    main()

"""The residual monitor's and the loss-of-control detector's cost per sample: compiled against the Python before.

In one process, interleaved over rounds (thread CPU time): the compiled kernels
(flexarm_core/identify/monitor_kernel.py, loss_kernel.py) against the float | ndarray Python definitions they
replaced (bench/python_monitor.py, bench/python_divergence.py), fed the same inputs:

- the detector: one run's tip error and saturation (a default run's recorded signals, 1,500 samples)
  through ``RunSession``'s call, and a batch of ``--members`` through the batch engine's;
- the monitor: a running fit fed a moving, resting and noisy link (80 % of samples judged, as when not
  identifying), its state after each sample copied beforehand, through one run's ``update`` and a
  batch's (the running fit's statistics included: the monitor asks for them).

    PYTHONPATH=. python bench/bench_supervision_kernels.py [--rounds 5] [--members 1000]
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import time

import numpy as np

from bench import python_divergence as old_dv
from bench.python_monitor import PythonResidualMonitor
from flexarm_core import Config, simulate
from flexarm_core.identify.monitor import ResidualMonitor
from flexarm_core.identify.running_fit import RunningFit
from flexarm_core.supervise import loss_kernel as lk
from flexarm_core.supervise.divergence import DivergencePlan

TS = 2e-3


def _clock(fn: object, *args: object) -> float:
    t0 = time.thread_time()
    fn(*args)  # type: ignore[operator]
    return time.thread_time() - t0


def _detector_one(python: bool, e: list[float], sat: list[bool], w: list[float]) -> None:
    cfg = Config()
    if python:
        plan = old_dv.DivergencePlan.of(cfg.divergence, sample_time=TS)
        state = old_dv.LossState.new(plan, w[0])
        step = old_dv.step
        for i in range(len(e)):
            newly, recovered = step(plan, state, i * TS, e[i], sat[i], w[i])
            if newly or recovered:
                pass
    else:
        kplan = DivergencePlan.of(cfg.divergence, sample_time=TS)
        values, s, kstep = kplan.values, kplan.states(w[0]), lk.step_compiled
        for i in range(len(e)):
            if kstep(values, s, i * TS, e[i], sat[i], w[i]):
                pass


def _detector_batch(python: bool, e: np.ndarray, sat: np.ndarray, w: np.ndarray) -> None:
    cfg = Config()
    b = e.shape[1]
    if python:
        plan = old_dv.DivergencePlan.of(cfg.divergence, sample_time=TS)
        state = old_dv.LossState.new(plan, w[0].copy())
        for i in range(e.shape[0]):
            old_dv.step(plan, state, t=i * TS, tip_error=e[i], saturated=sat[i], omega0=w[i], active=True)
    else:
        kplan = DivergencePlan.of(cfg.divergence, sample_time=TS)
        s, stopped, codes = kplan.states(w[0].copy()), np.zeros(b, dtype=bool), np.zeros(b, dtype=np.int64)
        for i in range(e.shape[0]):
            lk.step_batch(kplan.values, s, i * TS, e[i], sat[i], w[i], stopped, codes)


def _link(steps: int, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    t = np.arange(steps) * TS
    moving = (np.arange(steps) % 600 < 400)[:, None]
    phi = moving * np.sin(np.outer(t, np.full(size, 5.0))) * 0.02 + rng.normal(0.0, 2e-4, (steps, size))
    accel = phi * rng.uniform(6.0, 12.0, size) ** 2 + rng.normal(0.0, 0.05, phi.shape)
    return accel, phi, rng.normal(0.0, 1e-3, phi.shape), rng.random(phi.shape) < 0.8


def _fits(accel: np.ndarray, phi: np.ndarray, gamma: np.ndarray) -> list[RunningFit]:
    """The running fit after each sample (copies), so that the monitor's clock runs without the fit's."""
    cfg = Config()
    size = accel.shape[1]
    fit = RunningFit(window=cfg.estimator.residual_window, sample_time=TS, n_over_c=0.1)
    if size > 1:
        fit.members(size)
    out = []
    for i in range(accel.shape[0]):
        if size > 1:
            fit.accumulate(accel[i], phi[i], gamma[i])
        else:
            fit.accumulate(float(accel[i, 0]), float(phi[i, 0]), float(gamma[i, 0]))
        out.append(copy.deepcopy(fit, {id(fit._fk): fit._fk}))  # the kernel module is shared, not copied
    return out


def _monitor(python: bool, fits: list[RunningFit], judged: np.ndarray) -> None:
    cfg = Config()
    size = judged.shape[1]
    batch = size > 1
    cls = PythonResidualMonitor if python else ResidualMonitor
    m = cls(cfg.estimator, sample_time=TS, fit=fits[0], size=size if batch else None)
    w: object = np.full(size, 9.0) if batch else 9.0
    j: object = judged if batch else judged[:, 0].tolist()
    for i in range(len(fits)):
        m.fit = fits[i]
        m.update(w, j[i])  # type: ignore[index]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--members", type=int, default=1000)
    args = ap.parse_args()
    cols = simulate(Config(), seed=1).columns
    limit = Config().plant.voltage_limit
    e1 = (cols["theta_t"] - cols["theta_t_ref"]).tolist()
    sat1 = (np.abs(cols["u"]) >= limit).tolist()
    w1 = cols["omega0_used"].tolist()
    n = len(e1)
    rng = np.random.default_rng(2)
    eb = np.ascontiguousarray(np.array(e1)[:300, None] * rng.uniform(0.5, 2.0, args.members))
    satb = np.ascontiguousarray(rng.random(eb.shape) < 0.1)
    wb = np.ascontiguousarray(np.array(w1)[:300, None] * np.ones(args.members))
    link1, linkb = _link(n, 1), _link(300, args.members)
    fits1, fitsb = _fits(*link1[:3]), _fits(*linkb[:3])
    rows: dict[str, list[float]] = {}
    _detector_one(False, e1[:10], sat1[:10], w1[:10])  # compiled code loaded before the clock runs
    for _ in range(args.rounds):
        for python in (True, False):
            name = "python" if python else "compiled"
            rows.setdefault(f"detector, one run [us/sample] {name}", []).append(
                _clock(_detector_one, python, e1, sat1, w1) / n * 1e6)
            rows.setdefault(f"detector, batch of {args.members} [us/sample] {name}", []).append(
                _clock(_detector_batch, python, eb, satb, wb) / 300 * 1e6)
        for python in (True, False):
            name = "python" if python else "compiled"
            rows.setdefault(f"monitor, one run [us/sample] {name}", []).append(
                _clock(_monitor, python, fits1, link1[3]) / n * 1e6)
            rows.setdefault(f"monitor, batch of {args.members} [us/sample] {name}", []).append(
                _clock(_monitor, python, fitsb, linkb[3]) / 300 * 1e6)
    print(f"median of {args.rounds} rounds, thread CPU time, load {os.getloadavg()[0]:.1f}")
    print()
    print("| block | Python (before) | compiled | compiled / Python |")
    print("| --- | --- | --- | --- |")
    for key in dict.fromkeys(k.rsplit(" ", 1)[0] for k in rows):
        py, co = statistics.median(rows[f"{key} python"]), statistics.median(rows[f"{key} compiled"])
        print(f"| {key} | {py:.2f} | {co:.2f} | {co / py:.2f} |")


if __name__ == "__main__":
    main()

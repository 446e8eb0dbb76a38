"""The re-plan's join search: the Python it replaced, a vectorised numpy form, and the compiled kernel.

Collects the searches a batch of the sweep's runs makes (``--runs`` members, omega0 8-30 rad/s, 2 s, the
product's defaults; each search's offsets, the nominal on its check grid, 1/omega0^2 and the limit), then
times per search, thread CPU, the median of ``--rounds`` rounds:

- ``python``: bench/python_join.shortest, the bisection as plan_join ran it before it was compiled (a 10x10
  solve, Horner over the grid and the voltage per candidate, a dozen numpy calls each);
- ``numpy, every candidate``: the 14 candidates at once ((14, 10) coefficients, Horner over (14, n), the
  peak per candidate), then the same bisection over the 14 answers;
- ``compiled``: flexarm_core.control.join_kernel.shortest, as plan_join calls it;

with the ratio to ``python``, and checks that the three choose the same join. The nominal's sampling on the
grid (RestToRest.sample, shared by the members that re-plan at a sample) is timed apart. The machine may be
shared: only figures of the same run compare.

    python bench/bench_join.py [--runs 64] [--rounds 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

from bench.python_join import _HINV, FALLING  # noqa: E402
from bench.python_join import shortest as python_shortest  # noqa: E402
from flexarm_core import Config, apply_overrides, tip_mass_from_omega0  # noqa: E402
from flexarm_core.batch import run_batch  # noqa: E402
from flexarm_core.control import join_kernel as jk  # noqa: E402
from flexarm_core.control import replan  # noqa: E402
from flexarm_core.control.trajectory import RestToRest  # noqa: E402

Case = tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float, float, float]


def collect(runs: int) -> list[Case]:
    """The searches (jk.shortest's arguments) of a batch of ``runs`` 2 s runs on arms of 8-30 rad/s."""
    cases: list[Case] = []
    real = jk.shortest

    def spy(offsets: np.ndarray, nominal_on: np.ndarray, grid: np.ndarray, t: float, iw2: float, A: float,
            B: float, limit: float, *rest: Any) -> int:  # fmt: skip
        cases.append((offsets, nominal_on, grid, t, iw2, A, B, limit))
        return int(real(offsets, nominal_on, grid, t, iw2, A, B, limit, *rest))

    configs = [apply_overrides(Config(), {"plant.tip_mass": tip_mass_from_omega0(float(w)), "run.duration": 2.0})
               for w in np.linspace(8.0, 30.0, runs)]  # fmt: skip
    jk.shortest = spy  # type: ignore[assignment]
    try:
        run_batch(configs, list(range(runs)))
    finally:
        jk.shortest = real
    return cases


def vectorised(offsets: np.ndarray, nominal_on: np.ndarray, grid: np.ndarray, t: float, iw2: float, A: float,
               B: float, limit: float) -> int:  # fmt: skip
    """Every candidate's peak voltage at once, then plan_join's bisection over the answers."""
    lengths = replan._LENGTHS
    powers = replan._LENGTHS_K  # (m, 5)
    scaled = np.zeros((lengths.size, 10))
    scaled[:, :5] = offsets * powers
    coefs = scaled @ _HINV.T  # (m, 10) ascending powers of s
    s = (grid[None, :] - t) / lengths[:, None]  # (m, n)
    inside = grid[None, :] <= t + lengths[:, None] + 1e-12
    r = []
    for k in range(5):
        c = coefs[:, k:] * FALLING[k, : 10 - k] / powers[:, k : k + 1]
        acc = np.zeros_like(s)
        for j in range(9 - k, -1, -1):
            acc = acc * s + c[:, j : j + 1]
        r.append(nominal_on[k] + acc)
    v = np.abs((iw2 * r[4] + r[2]) / A + B / A * (iw2 * r[3] + r[1]))
    fits = np.max(np.where(inside, v, 0.0), axis=1) <= limit
    lo, hi = 0, lengths.size - 1
    if not fits[hi]:
        return -1
    while lo < hi:
        mid = (lo + hi) // 2
        hi, lo = (mid, lo) if fits[mid] else (hi, mid + 1)
    return hi


def per_search(form: Any, cases: list[Case]) -> float:
    """Thread CPU time [us] per search of ``form`` over ``cases``."""
    t0 = time.thread_time_ns()
    for case in cases:
        form(*case)
    return (time.thread_time_ns() - t0) / len(cases) * 1e-3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    cases = collect(args.runs)

    def python(o: np.ndarray, n: np.ndarray, g: np.ndarray, t: float, iw2: float, A: float, B: float,
               limit: float) -> int:  # fmt: skip
        return python_shortest(tuple(o.tolist()), n, g, t, iw2=iw2, A=A, B=B, limit=limit)

    def compiled(o: np.ndarray, n: np.ndarray, g: np.ndarray, t: float, iw2: float, A: float, B: float,
                 limit: float) -> int:  # fmt: skip
        return int(jk.shortest(o, n, g, t, iw2, A, B, limit, replan._LENGTHS, replan._LENGTHS_K, jk.HINV,
                               jk.FALLING))  # fmt: skip

    forms = {"python": python, "numpy, every candidate": vectorised, "compiled": compiled}
    chosen = {name: [f(*c) for c in cases] for name, f in forms.items()}
    same = all(chosen[name] == chosen["python"] for name in forms)
    times: dict[str, list[float]] = {name: [] for name in forms}
    sample: list[float] = []
    reference = RestToRest(Config().trajectory)
    for _ in range(args.rounds):
        for name, f in forms.items():
            times[name].append(per_search(f, cases))
        t0 = time.thread_time_ns()
        for case in cases:
            reference.sample(case[2])
        sample.append((time.thread_time_ns() - t0) / len(cases) * 1e-3)
    print(f"{len(cases)} searches of {args.runs} runs; the same join chosen by every form: {same}\n")
    print("| form | per search [us] | / python |\n| --- | --- | --- |")
    base = statistics.median(times["python"])
    for name in forms:
        med = statistics.median(times[name])
        print(f"| {name} | {med:.1f} | {med / base:.3f} |")
    print(f"\nthe nominal sampled on a check grid (RestToRest.sample): {statistics.median(sample):.1f} us")


if __name__ == "__main__":
    main()

"""What choosing the outer pole for the noise voltage costs a retune (flexarm_core/control/tuning.py).

A retune computes its design inside the control period that applies it. This times the retune's
design with the noise-voltage limit (:func:`flexarm_core.control.tuning.outer_design`: the pole from the
run's table, then the discrete coefficients) against two named alternatives: the design without
the limit (:func:`flexarm_core.control.discrete.outer_discrete` alone, main's retune) and the search the
table replaces (:func:`flexarm_core.control.tuning.solve_outer_pole`); and the table's build, paid once
where the run's plan is prepared (:func:`flexarm_core.control.plan.prepare_run`). Shares are of the 2 ms
control period.

    python bench/bench_tuning.py [--repeats 30]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flexarm_core import Config, apply_overrides
from flexarm_core.control import noise_voltage as nv
from flexarm_core.control import tuning
from flexarm_core.control.discrete import outer_discrete

CASES = (  # (label, omega0 [rad/s], noise x the default)
    ("nominal arm, set pole kept", 15.2, 1.0),
    ("heavy arm, pole lowered", 3.0, 1.0),
    ("softest arm, pole lowered", 2.53, 1.0),
    ("softest arm at 10x noise, bound out of reach", 2.53, 10.0),
)


def _time(fn: Callable[[], object], repeats: int, *, before: Callable[[], None] = lambda: None) -> float:
    samples = []
    for _ in range(repeats):
        before()
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    base = Config()
    h = base.run.sample_time
    print(f"{platform.machine()}, Python {platform.python_version()}; median of {args.repeats}\n")
    print("| case | outer pole [rad/s] | retune design, limit on (table) [us] | limit off (main) [us] |"
          " the search instead [ms] (evaluations) | search / table | search's share of the period |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for label, w, noise in CASES:
        cfg = apply_overrides(base, {"sensors.torque_noise_std": noise * base.sensors.torque_noise_std})
        poles = tuning.pole_table(cfg)  # the run's plan holds it

        table = _time(lambda: tuning.outer_design(cfg, w, poles), args.repeats)  # noqa: B023
        main = _time(lambda: outer_discrete(w, 10.0, h, "emulation"), args.repeats)  # noqa: B023
        search = _time(lambda: tuning.solve_outer_pole(cfg, w), args.repeats)  # noqa: B023
        evaluations = _evaluations(lambda: tuning.solve_outer_pole(cfg, w))  # noqa: B023
        print(f"| {label} | {tuning.tuned_outer_pole(cfg, w, poles):.3g} | {1e6 * table:.0f} | {1e6 * main:.0f} |"
              f" {1e3 * search:.2f} ({evaluations}) | {search / table:.0f}x | {100 * search / h:.0f} % |")
    build = _time(lambda: tuning.pole_table(base), 5)
    built = tuning.pole_table(base)
    assert built is not None
    print(f"\nThe table (default config, {len(built.log_omega0)} omega0): built in {1e3 * build:.0f} ms,"
          " once per run where its plan is prepared, off the real-time loop.")


def _evaluations(fn: Callable[[], object]) -> int:
    """How many times ``fn`` evaluates the noise model."""
    model, count = nv._rms, [0]

    def counted(*args: object) -> float:
        count[0] += 1
        return model(*args)  # type: ignore[arg-type]

    nv._rms = counted  # type: ignore[assignment]
    try:
        fn()
    finally:
        nv._rms = model  # type: ignore[assignment]
    return count[0]


if __name__ == "__main__":
    main()

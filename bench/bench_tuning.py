"""What choosing the outer pole for the noise voltage costs a retune (flexarm_core/tuning.py).

A retune computes its design inside the control period that applies it. This times the retune's
design with the noise-voltage limit (:func:`flexarm_core.tuning.outer_design`: the pole from the
run's table, then the discrete coefficients) against two named alternatives: the design without
the limit (:func:`flexarm_core.discrete.outer_discrete` alone, main's retune) and the search the
table replaces (:func:`flexarm_core.tuning.solve_outer_pole`, caches cleared); and the table's
build, paid once by the run's first design. Shares are of the 2 ms control period.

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

from flexarm_core import Config, apply_overrides, tuning
from flexarm_core import noise_voltage as nv
from flexarm_core.discrete import arm_zoh, outer_discrete

CASES = (  # (label, omega0 [rad/s], noise x the default)
    ("nominal arm, set pole kept", 15.2, 1.0),
    ("heavy arm, pole lowered", 3.0, 1.0),
    ("softest arm, pole lowered", 2.53, 1.0),
    ("softest arm at 10x noise, bound out of reach", 2.53, 10.0),
)


def _clear_models() -> None:
    for f in (nv._rms, arm_zoh, tuning._solved, outer_discrete):
        f.cache_clear()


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
        tuning.pole_table(cfg)  # the run's first design built it

        def fresh_coefficients() -> None:
            outer_discrete.cache_clear()  # a retune's omega0 is new: its coefficients are computed

        table = _time(lambda: tuning.outer_design(cfg, w), args.repeats, before=fresh_coefficients)  # noqa: B023
        main = _time(lambda: outer_discrete(w, 10.0, h, "emulation"), args.repeats, before=fresh_coefficients)  # noqa: B023
        search = _time(lambda: tuning.solve_outer_pole(cfg, w), args.repeats, before=_clear_models)  # noqa: B023
        _clear_models()
        tuning.solve_outer_pole(cfg, w)
        evaluations = nv._rms.cache_info().misses
        print(f"| {label} | {tuning.tuned_outer_pole(cfg, w):.3g} | {1e6 * table:.0f} | {1e6 * main:.0f} |"
              f" {1e3 * search:.2f} ({evaluations}) | {search / table:.0f}x | {100 * search / h:.0f} % |")
    tuning._TABLES.clear()
    _clear_models()
    build = _time(lambda: tuning.pole_table(base), 5, before=lambda: (tuning._TABLES.clear(), _clear_models()))
    print(f"\nThe table (default config, {len(tuning.pole_table(base)[0])} omega0): built in {1e3 * build:.0f} ms,"
          " once per run (its first design), before the loop's first period.")


if __name__ == "__main__":
    main()

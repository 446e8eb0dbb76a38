"""The voltage the sensors' noise drives through the loop, and what bounding it costs (flexarm_core/control/tuning.py).

1. The model against the simulated arm: the loop tuned at the truth, no adaptation, at rest
   (8 s, seed 3), the noise-voltage limit off: predicted RMS (flexarm_core/control/noise_voltage.py) and
   the measured RMS of u after the first second, with the saturated share.
2. The named alternatives for ``controller.max_noise_voltage`` (0 = off: main's loop, and 2.5, 4,
   6 V) on the heavy end of the tip-mass range (omega0 6.5 down to 2.53 rad/s), the
   payload-change scenario's four moves without a change (guess 9, adaptive, seed 0, batch
   engine): the amplifier's saturated share over the run, the RMS true tip error over each move's
   1.5 s (move + dwell) from its start on the schedule, and the runs that lost control.

    python bench/bench_noise_voltage.py [--out bench/RESULTS.md] [--noise 1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sections  # bench/, this script's directory

from flexarm_core import Config, apply_overrides, scenario_config, simulate
from flexarm_core.batch import run_batch
from flexarm_core.config.params import tip_mass_from_omega0
from flexarm_core.control.noise_voltage import noise_voltage_rms
from flexarm_core.control.tuning import outer_choice
from flexarm_core.run.summary import moves_of

MODEL_OMEGA0 = (4.5, 6.0, 9.0, 15.0, 30.0, 80.0)
HEAVY_MASSES = tuple(float(m) for m in np.geomspace(0.15, 1.0, 8))  # omega0 6.5 .. 2.53 rad/s
BOUNDS = (0.0, 2.5, 4.0, 6.0)


def model_rows(noise: float) -> list[str]:
    base = Config()
    lines = ["| omega0 [rad/s] | predicted [V RMS] | simulated [V RMS] | simulated / predicted | saturated |",
             "|---|---|---|---|---|"]  # fmt: skip
    for w in MODEL_OMEGA0:
        cfg = apply_overrides(base, {
            "plant.tip_mass": tip_mass_from_omega0(w), "controller.omega0_initial": w, "controller.adapt": False,
            "estimator.auto_reidentify": False, "trajectory.amplitude": 0.0, "run.duration": 8.0,
            "run.known_shadow_max": 0.0, "controller.max_noise_voltage": 0.0,
            "sensors.torque_noise_std": noise * base.sensors.torque_noise_std,
        })  # fmt: skip
        w_arm = cfg.plant.omega0
        predicted = noise_voltage_rms(cfg, w_arm, cfg.controller.outer_pole)
        u = simulate(cfg, seed=3).columns["u"][500:]
        measured = float(np.sqrt(np.mean(u**2)))
        saturated = float(np.mean(np.abs(u) >= cfg.plant.voltage_limit))
        lines.append(f"| {w_arm:.2f} | {predicted:.3f} | {measured:.3f} | {measured / predicted:.3f} |"
                     f" {100 * saturated:.1f} % |")  # fmt: skip
    return lines


def move_windows(cfg: Config, *, t_last: float) -> list[tuple[float, float]]:
    """Each started move's window [s]: from its start on the schedule over move_time + dwell_time."""
    p = cfg.trajectory
    return [(m.t_start, m.t_start + p.move_time + p.dwell_time) for m in moves_of(p, t_last=t_last)]


def tradeoff_rows(noise: float) -> list[str]:
    base = scenario_config("payload-change")
    head = "| max_noise_voltage [V] | " + " | ".join(
        f"{apply_overrides(base, {'plant.tip_mass': m}).plant.omega0:.2f} rad/s" for m in HEAVY_MASSES
    ) + " |"
    lines = ["Each cell: outer pole in use at the end [rad/s]; saturated share; RMS tip error of moves 1/2/3/4"
             " [mrad] over each move's 1.5 s from its start; L = a loss of control"
             " was declared.", "", head,
             "|---|" + "---|" * len(HEAVY_MASSES)]  # fmt: skip
    for bound in BOUNDS:
        cfgs = [apply_overrides(base, {
            "plant.tip_mass": m, "payload.change_time": None, "controller.max_noise_voltage": bound,
            "sensors.torque_noise_std": noise * base.sensors.torque_noise_std, "run.known_shadow_max": 0.0,
        }) for m in HEAVY_MASSES]  # fmt: skip
        b = run_batch(cfgs, [0] * len(cfgs), record=True)
        cells = []
        for j, c in enumerate(cfgs):
            t, u = b.columns["t"][j], b.columns["u"][j]
            e = b.columns["theta_t_true"][j] - b.columns["theta_t_ref"][j]
            moves = [float(np.sqrt(np.mean(e[(t >= lo - 1e-9) & (t < hi - 1e-9)] ** 2)))
                     for lo, hi in move_windows(c, t_last=float(t[-1]))]  # fmt: skip
            pole = outer_choice(c, float(b.runs["omega0_final"][j])).pole
            cells.append(f"{pole:.2f}; {100 * np.mean(np.abs(u) >= c.plant.voltage_limit):.0f} %; "
                         + "/".join(f"{1e3 * x:.1f}" for x in moves)
                         + ("; L" if b.loss_of_control[j] is not None else ""))  # fmt: skip
        lines.append(f"| {bound:g}{' (off: main)' if bound == 0 else ''} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="write the section into this markdown file (bench/RESULTS.md)")
    ap.add_argument("--noise", type=float, default=1.0, help="x the default torque noise (default 1)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    lines = [f"Noise {args.noise:g}x the default. The model against the simulated arm (limit off, at rest, 8 s):", "",
             *model_rows(args.noise), "", "The bound's alternatives on the heavy end (guess 9, adaptive, seed 0):", "",
             *tradeoff_rows(args.noise), "",
             f"`python bench/bench_noise_voltage.py --noise {args.noise:g}`"
             f" ({time.perf_counter() - t0:.0f} s)"]  # fmt: skip
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        sections.write_section(args.out, text, begin=f"<!-- bench_noise_voltage_{args.noise:g}x:begin -->",
                               end=f"<!-- bench_noise_voltage_{args.noise:g}x:end -->",
                               title="## The voltage the sensors' noise drives (bench_noise_voltage.py)")  # fmt: skip


if __name__ == "__main__":
    main()

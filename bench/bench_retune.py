"""What a retune does to theta_m_ref and the voltage: reinit vs ramp vs the paper's raw swap.

For each seed the adaptive run is paired with the same seed's run without
adaptation: both are identical up to the update sample k, so at k the
difference is what the retune itself does. Per mode, the maximum over the
seeds of:

- ``step`` |theta_m_ref(k) - theta_m_ref_fixed(k)| [rad] at the update sample;
- ``ramp step``: the largest per-period step the law change adds,
  max over k..k+W of |d theta_m_ref - d theta_m_ref_fixed| [rad] (d: first difference; includes noise);
- ``du``  |u(k) - u_fixed(k)| [V] at the update sample, and max |u| over k..k+W;
- ``sat``: saturated samples in k..k+W where the fixed run is not saturated;
- ``rms``: RMS tip error (true tip) over 0.5 s after the update [rad].

    python bench/bench_retune.py [--seeds 20] [--window 50]
"""

from __future__ import annotations

import argparse

import numpy as np

from flexarm_core import apply_overrides, scenario_config, simulate
from flexarm_core.config.overrides import parse_sets


def measure(scenario: str, overrides: dict[str, object], seeds: int, window: int) -> dict[str, float]:
    cfg = apply_overrides(scenario_config(scenario), overrides)
    fixed = apply_overrides(cfg, {"controller.adapt": False})
    rows = []
    for seed in range(seeds):
        run = simulate(cfg, seed=seed)
        a, f = run.columns, simulate(fixed, seed=seed).columns
        t_update = next(e["t"] for e in run.events if e["type"] == "omega0_update")
        k = int(np.searchsorted(a["t"], t_update - 1e-9))
        assert np.array_equal(a["u"][:k], f["u"][:k])  # identical until the update
        sl = slice(k, k + window)
        lim = cfg.plant.voltage_limit
        d_a, d_f = np.diff(a["theta_m_ref"][k - 1 : k + window]), np.diff(f["theta_m_ref"][k - 1 : k + window])
        err = a["theta_t_true"] - a["theta_t_ref"]
        after = (a["t"] >= t_update) & (a["t"] < t_update + 0.5)
        rows.append((
            abs(a["theta_m_ref"][k] - f["theta_m_ref"][k]),
            float(np.max(np.abs(d_a - d_f))),
            abs(a["u"][k] - f["u"][k]),
            float(np.max(np.abs(a["u"][sl]))),
            int(np.sum((np.abs(a["u"][sl]) >= lim) & (np.abs(f["u"][sl]) < lim))),
            float(np.sqrt(np.mean(err[after] ** 2))),
            float(np.max(np.abs(a["u"][:k]))),
        ))  # fmt: skip
    m = np.array(rows)
    keys = ("step", "ramp_step", "du", "max_u_window", "sat", "rms_after", "max_u_before")
    return {key: float(m[:, i].max()) for i, key in enumerate(keys)} | {"rms_after_mean": float(m[:, 5].mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--set", action="append", default=[], help="extra KEY=VALUE overrides")
    args = ap.parse_args()
    extra = parse_sets(args.set)
    modes = [("none", {}), ("reinit", {}), ("ramp 5", {"controller.ramp_periods": 5}),
             ("ramp 25", {"controller.ramp_periods": 25}), ("ramp 100", {"controller.ramp_periods": 100})]  # fmt: skip
    print(f"max over {args.seeds} seeds; window W = {args.window} periods after the update; extra {extra}")
    print("| scenario | retune | step [rad] | per-period step [rad] | du at k [V] | max abs(u) in W [V] | sat in W"
          " | max abs(u) before [V] | RMS tip err 0.5 s after, max (mean) [rad] |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for scenario in ("paper-exp1", "paper-exp2"):
        for label, ov in modes:
            r = measure(scenario, {"controller.retune": label.split()[0], **ov, **extra}, args.seeds, args.window)
            print(f"| {scenario} | {label} | {r['step']:.3g} | {r['ramp_step']:.3g} | {r['du']:.3g} |"
                  f" {r['max_u_window']:.3g} | {r['sat']:.0f} | {r['max_u_before']:.3g} |"
                  f" {r['rms_after']:.4g} ({r['rms_after_mean']:.4g}) |")  # fmt: skip


if __name__ == "__main__":
    main()

"""bench_first_move's runs: a case's config, a stepped session, and the RMS tip error over a move's window."""

from __future__ import annotations

import numpy as np

from flexarm_core import Config, RunSession, apply_overrides
from flexarm_core.params import tip_mass_from_omega0

WINDOW = 1.5  # s of the move judged
NO_SHADOW = {"run.known_shadow_max": 0.0}  # the bench runs its own known loop


def cfg_for(base: Config, w: float, noise: float, extra: dict[str, object]) -> Config:
    return apply_overrides(base, {
        "plant.tip_mass": tip_mass_from_omega0(w),
        "sensors.torque_noise_std": noise * Config().sensors.torque_noise_std,
        **NO_SHADOW,
        **extra,
    })  # fmt: skip


def run_session(cfg: Config, seed: int, *, retune_at: float | None = None, follow_truth: bool = False) -> RunSession:
    """Step a session; ``retune_at`` [s]: set omega0 to the truth then; ``follow_truth``: at every truth change."""
    s = RunSession(cfg, seed=seed)
    n = round(cfg.run.duration / cfg.run.sample_time)
    w_now = s.controller.omega0
    for k in range(n):
        if retune_at is not None and abs(k * cfg.run.sample_time - retune_at) < 1e-9:
            s.controller.set_omega0(cfg.plant.omega0, t=s.t, reason="oracle")
        s.step()
        if follow_truth and s.last_truth is not None and s.last_truth[1] != w_now:
            w_now = s.last_truth[1]
            s.controller.set_omega0(w_now, t=s.t, reason="truth")
    return s


def move_rms(s: RunSession, index: int) -> tuple[float, float]:
    """RMS [rad] of true tip - reference over [start, start + WINDOW) of move ``index``; the share before the update."""
    r = s.result()
    c, mv = r.columns, r.summary["moves"][index]
    t = c["t"]
    sel = (t >= mv["t_start"] - 1e-9) & (t < mv["t_start"] + WINDOW - 1e-9)
    e = (c["theta_t_true"] - c["theta_t_ref"])[sel]
    ups = [ev["t"] for ev in r.summary["events"] if ev["type"] == "omega0_update"]
    inside = [u for u in ups if u >= mv["t_start"] - 1e-9]
    # the first update in the move; an update before the move (the probe's) puts nothing before it
    tu = inside[0] if inside else (mv["t_start"] if ups else np.inf)
    pre = float(np.sum(e[t[sel] < tu] ** 2) / max(np.sum(e * e), 1e-300))
    return float(np.sqrt(np.mean(e * e))), pre


def q(x: list[float], p: float) -> float:
    return float(np.percentile(np.asarray(x, float), p)) if x else float("nan")


def window_rms(cols: dict[str, np.ndarray], t_start: float) -> float:
    """RMS [rad] of true tip - reference over [t_start, t_start + WINDOW) of ``cols``."""
    t = cols["t"]
    sel = (t >= t_start - 1e-9) & (t < t_start + WINDOW - 1e-9)
    e = (cols["theta_t_true"] - cols["theta_t_ref"])[sel]
    return float(np.sqrt(np.mean(e * e)))

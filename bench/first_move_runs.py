"""bench_first_move's runs: a case's config, a stepped session, and the RMS tip error over a move's window."""

from __future__ import annotations

import numpy as np

from flexarm_core import Config, RunSession, apply_overrides, scenario_config
from flexarm_core.config.params import tip_mass_from_omega0
from flexarm_core.config.scenarios import PAPER_SCHEDULE

WINDOW = 1.5  # s of the move judged
NO_SHADOW = {"run.known_shadow_max": 0.0}  # the bench runs its own known loop
LOOPS = ("paper", "defaults", "early", "early+replan")
#: the paper's schedule on the defaults with the reference not re-planned: the update at the freeze at Delta, a 2 s
#: run (the base of "early" and "early+replan", so the loops keep their meaning whatever the defaults are)
UNHELD: dict[str, object] = {**PAPER_SCHEDULE, "controller.replan": False, "controller.provisional_start": 0.0}
#: the move re-planned from the arm's state at each omega0 update, provisional retunes from 0.12 s into the move
#: (flexarm_core/control/replan.py; the batch engine models it too): the defaults' since they won the figure from
#: the request
REPLAN: dict[str, object] = {"controller.replan": True, "controller.provisional_start": 0.12}


def known_overrides(w: float) -> dict[str, object]:
    """The known-omega0 loop on the defaults: the true omega0 ``w`` [rad/s] from the start, no adaptation (so no
    identification)."""
    return {"controller.omega0_initial": w, "controller.adapt": False}


def loop_spec(name: str, sets: dict[str, object] | None = None) -> tuple[Config, dict[str, object]]:
    """Loop ``name`` of :data:`LOOPS`: its base config and the overrides it adds (``sets`` on top of them). "early"
    and "early+replan" start from the defaults on the paper's schedule (:data:`UNHELD`), so each names what it
    adds; "defaults" is Config() itself."""
    sets = sets or {}
    early: dict[str, object] = {"estimator.early_update": True}
    unheld = apply_overrides(Config(), UNHELD)
    specs: dict[str, tuple[Config, dict[str, object]]] = {
        "paper": (scenario_config("paper-exp1"), {}), "defaults": (Config(), {**sets}),
        "early": (unheld, {**early, **sets}), "early+replan": (unheld, {**early, **REPLAN, **sets}),
    }  # fmt: skip
    if name not in specs:
        raise ValueError(f"unknown loop {name!r}; known: {', '.join(LOOPS)}")
    return specs[name]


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
    # the first update in the move; an update before the move puts nothing before it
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

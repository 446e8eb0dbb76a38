"""bench_trust's runs: the cells (method, noise, payload change), each run's config, and the figures read from it.

Run i of a cell has seed i and tip mass i of a log grid over the whole allowed range of ``plant.tip_mass``,
the payload-change scenario's moves, 10 s, automatic re-identification on; with a payload change the mass
doubles at the cell's change time (halves where doubling leaves the range). :func:`figures` reads a run's
summary, events and columns only, never private state; the truth is computed from the config.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_core import PARAM_SPECS, Config, apply_overrides, omega0_from_tip_mass, scenario_config, simulate
from flexarm_core.batch import run_batch

METHODS = ("algebraic", "svf-ls")
NOISE = (1.0, 2.0, 5.0, 10.0)  # x the default torque noise (1e-5 N m)
OFF = 0.02  # "more than 2 % off the truth" (issue 9)
_CHANGE = scenario_config("payload-change").payload.change_time
assert _CHANGE is not None
CHANGE_TIME: float = _CHANGE  # s, as in the payload-change scenario (3.7 s, near the end of its second move)
DURATION = 10.0  # s


@dataclass(frozen=True)
class Cell:
    method: str
    noise: float
    payload: bool
    #: ``--set`` overrides on top of the cell's (dotted key, value) pairs: a named alternative to measure
    extra: tuple[tuple[str, Any], ...] = ()
    #: when the payload changes [s] (with ``payload``): the scenario's, or another phase of its moves (--change-phases)
    change_time: float = CHANGE_TIME


def tip_masses(n: int) -> np.ndarray:
    """``n`` tip masses [kg], log-spaced over the whole allowed range (even steps in omega0's log)."""
    spec = PARAM_SPECS["plant.tip_mass"]
    assert spec.low is not None and spec.high is not None
    return np.geomspace(spec.low, spec.high, n)


def new_mass(m: float) -> float:
    high = PARAM_SPECS["plant.tip_mass"].high
    assert high is not None
    return 2.0 * m if 2.0 * m <= high else 0.5 * m


def config_of(cell: Cell, tip_mass: float) -> Config:
    noise = PARAM_SPECS["sensors.torque_noise_std"]
    default_noise = Config().sensors.torque_noise_std
    assert noise.high is not None and cell.noise * default_noise <= noise.high
    return apply_overrides(
        scenario_config("payload-change"),
        {
            "plant.tip_mass": tip_mass,
            "estimator.method": cell.method,
            "estimator.auto_reidentify": True,
            "sensors.torque_noise_std": cell.noise * default_noise,
            "run.duration": DURATION,
            "payload.change_time": cell.change_time if cell.payload else None,
            "payload.new_tip_mass": new_mass(tip_mass),
            "run.known_shadow_max": 0.0,  # the known-omega0 replay adds a figure, not a behaviour: skip its cost
            **dict(cell.extra),
        },
    )


def one_run(cell: Cell, i: int, n: int) -> dict[str, Any]:
    """The figures of run ``i`` of ``n`` in ``cell`` (plain floats and lists: cheap to pickle)."""
    cfg = config_of(cell, float(tip_masses(n)[i]))
    r = simulate(cfg, seed=i)
    s = r.summary
    return figures(cell, cfg, idents=s["identifications"], omega0_final=s["omega0_final"],
                   loss=s.get("loss_of_control") is not None, columns=r.columns, events=r.events)  # fmt: skip


def batch_runs(cell: Cell, n: int, *, chunk: int = 200) -> list[dict[str, Any]]:
    """:func:`one_run` for every run of ``cell`` by the batch engine (bit-identical to single runs,
    tests/test_batch_parity.py), ``chunk`` members at a time (the recorded columns take ~0.44 MB per run;
    a batch is the faster the more members it has: 24 runs took 20 s, 200 runs 40 s on a loaded core)."""
    masses = tip_masses(n)
    rows: list[dict[str, Any]] = []
    for lo in range(0, n, chunk):
        idx = range(lo, min(n, lo + chunk))
        cfgs = [config_of(cell, float(masses[i])) for i in idx]
        b = run_batch(cfgs, list(idx), record=True)
        for j, cfg in enumerate(cfgs):
            cols = {k: b.columns[k][j] for k in ("t", "theta_m_ref", "u")}
            rows.append(figures(cell, cfg, idents=b.identifications[j], omega0_final=float(b.runs["omega0_final"][j]),
                                loss=b.loss_of_control[j] is not None, columns=cols, events=b.events[j]))  # fmt: skip
    return rows


def truth_of(cell: Cell, cfg: Config) -> Any:
    """The plant's omega0 [rad/s] at time t [s] of a run of ``cell`` with config ``cfg``."""
    c, m0 = cfg.plant, cfg.plant.tip_mass

    def truth(t: float) -> float:
        m = cfg.payload.new_tip_mass if cell.payload and t >= cell.change_time - 1e-9 else m0
        return omega0_from_tip_mass(m, stiffness=c.stiffness, length=c.length)

    return truth


def figures(
    cell: Cell,
    cfg: Config,
    *,
    idents: list[dict[str, Any]],
    omega0_final: float,
    loss: bool,
    columns: dict[str, np.ndarray],
    events: list[dict[str, Any]],
) -> dict[str, Any]:
    """A run's figures from its identifications, final omega0, loss of control, columns and events."""
    c = cfg.plant
    truth = truth_of(cell, cfg)
    accepted = [(d["omega0_estimate"], truth(d["t_update"])) for d in idents if d["accepted"]]
    # stale: more than 2 % off the arm at the update, within 2 % of the arm at the window's start, and the
    # payload changed in between: an estimate of the arm before the change, accepted before the monitor
    # (which does not judge while identifying) could see it; the next identification corrects it
    stale = sum(
        cell.payload and d["t_start"] < cell.change_time - 1e-9 <= d["t_update"]
        and abs(d["omega0_estimate"] / truth(d["t_update"]) - 1.0) > OFF
        and abs(d["omega0_estimate"] / truth(d["t_start"]) - 1.0) <= OFF
        for d in idents if d["accepted"]
    )  # fmt: skip
    reids = [d for d in idents if d["reason"] != "start"]
    spurious = [d for d in reids if not (cell.payload and d["t_start"] >= cell.change_time - 1e-9)]
    # misfires: spurious re-identifications while the omega0 in use was identified in this run and right
    # (within 2 % of the truth): the monitor firing on noise. The rest re-identify an arm whose omega0 in
    # use is still the first tuning or was never right, where firing is the monitor's job.
    # retries: those that fired while the identification before them had failed (the omega0 in use is
    # then the first tuning or an older one the run's data no longer confirmed): a second attempt.
    misfires, retries = 0, 0
    for d in spurious:
        before = [a for a in idents if a["accepted"] and a["t_update"] is not None and a["t_update"] <= d["t_start"]]
        right = before and abs(before[-1]["omega0_estimate"] / truth(before[-1]["t_update"]) - 1.0) <= OFF
        if right and d["reason"] == "residual":  # a move's restart (reason "move") is not the monitor's
            misfires += 1
        previous = [a for a in idents if a["t_start"] < d["t_start"]]
        retries += bool(previous) and not previous[-1]["accepted"]
    t, ref, u = columns["t"], columns["theta_m_ref"], columns["u"]
    # The retune's step in theta_m_ref: the change of the per-sample increment at the retune sample, so the
    # reference's own motion (up to ~5 mrad per sample in a move) cancels; noise does not.
    d2 = np.abs(np.diff(ref, 2))  # d2[k - 2] belongs to sample k
    du = np.abs(np.diff(u))  # du[k - 1] belongs to sample k
    steps, dvs = [], []
    clipped_at: list[dict[str, Any]] = []  # the retunes into saturation, for --saturated-retunes
    # The loss-of-control fallback steps theta_m_ref on purpose (the outer feedback off: controller.py's
    # outer_feedback_off); a retune within 2 samples after it would be charged with that step.
    h = float(t[1] - t[0]) if t.size > 1 else 0.0
    fallbacks = [e["t"] for e in events if e["type"] == "loss_of_control"]
    for e in events:
        if e["type"] != "omega0_update" or any(0.0 <= e["t"] - f <= 2.5 * h for f in fallbacks):
            continue
        k = int(np.searchsorted(t, e["t"] - 1e-9))
        if 2 <= k < t.size:
            steps.append(float(d2[k - 2]))
            dvs.append(float(du[k - 1]))
            if abs(u[k]) >= c.voltage_limit:
                clipped_at.append({"t": float(t[k]), "omega0": truth(float(t[k])), "u": u[max(0, k - 5):k + 1].tolist(),
                                   "ref_step": float(ref[k] - ref[k - 1]),
                                   "onto": bool(abs(u[k - 1]) >= c.voltage_limit)})  # it was clipping already
    last = idents[-1]
    final_truth = truth(float(t[-1]))
    return {
        "accepted": len(accepted),
        "off": sum(abs(est / tru - 1.0) > OFF for est, tru in accepted),
        "stale": stale,
        "spurious": len(spurious),
        "misfires": misfires,
        "retries": retries,
        "detected": any(d["t_start"] >= cell.change_time - 1e-9 for d in reids) if cell.payload else None,
        "ends_failed": not last["accepted"],
        "final_off": abs(omega0_final / final_truth - 1.0) > OFF,
        "step": max(steps, default=0.0),
        "dv": max(dvs, default=0.0),
        "sat_at_retune": len(clipped_at),
        "sat_onto_clipping": sum(r["onto"] for r in clipped_at),
        "clipped_retunes": clipped_at,
        "median_u_step": float(np.median(du)) if du.size else 0.0,  # the run's chatter [V per sample]
        "noise_step": float(np.quantile(d2, 0.99)),  # the same figure at an ordinary sample (p99 of the run)
        "loss": loss,
    }

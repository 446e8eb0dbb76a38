"""The paper's figures for one run: omega0 estimate (Fig. 4), tracking (5), adaptive vs fixed (6), voltage (7)."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from flexarm_core import RunResult
from flexarm_core.run.known_shadow import fixed_omega0_columns
from server.textfiles import write_bytes_atomic


def fixed_omega0_twin(result: RunResult, *, seed: int) -> dict[str, np.ndarray]:
    """The same run (same seed, same noise) with adaptation off, on the run's reference timeline: Fig. 6's
    comparison, the recorder's columns."""
    return fixed_omega0_columns(result.config, seed)


def figure_titles(result: RunResult, *, comparison: bool) -> dict[str, str]:
    """The four panels' titles, saying what is drawn (a fixed-omega0 run is not "adaptive")."""
    ctl = result.config.controller
    how = "with on-line omega0" if ctl.adapt else f"with omega0 fixed at {ctl.omega0_initial:g} rad/s"
    if comparison:
        fig6 = "Fig. 6: adaptive vs fixed omega0"
    elif ctl.adapt:
        fig6 = "Fig. 6: adaptive (no fixed-omega0 comparison)"
    else:
        fig6 = f"tip angle, omega0 fixed at {ctl.omega0_initial:g} rad/s (no adaptation to compare)"
    fig4 = "Fig. 4: on-line estimation of omega0" + ("" if ctl.adapt else " (not applied: adapt off)")
    return {"fig4": fig4, "fig5": f"Fig. 5: trajectory tracking {how}", "fig6": fig6,
            "fig7": "Fig. 7: motor voltage"}


def update_instants(result: RunResult) -> list[float]:
    """When the controller took a new omega0 (s): none for a run that does not adapt, though
    its identification windows close."""
    if not result.config.controller.adapt:
        return []
    return [i["t_update"] for i in result.summary["identifications"] if i["t_update"] is not None]


def paper_figures(result: RunResult, path: Path, *, seed: int, comparison: dict[str, np.ndarray] | None = None) -> None:
    """Write a 2x2 PNG of Figs. 4-7 for ``result`` to ``path``."""
    if comparison is None and result.config.controller.adapt:
        comparison = fixed_omega0_twin(result, seed=seed)
    c = result.columns
    t = c["t"]
    titles = figure_titles(result, comparison=comparison is not None)
    adapt = result.config.controller.adapt
    fig, ax = plt.subplots(2, 2, figsize=(12, 7.5), sharex=True, constrained_layout=True)

    a = ax[0, 0]
    a.plot(t, c["omega0_estimate"], label="estimate", color="C0")
    a.plot(t, c["omega0_used"], label="used by the controller", color="C2", lw=1, ls="--")
    if np.isfinite(c["omega0_true"]).any():
        a.plot(t, c["omega0_true"], label="true", color="k", lw=0.8)
    instants = update_instants(result)
    for instant in instants:
        a.axvline(instant, color="C3", ls=":", lw=1)
    if instants:
        est = result.config.estimator
        rule = "early, once settled" if est.early_update else f"Delta = {est.delta:g} s"
        a.axvline(np.nan, color="C3", ls=":", lw=1, label=f"controller update ({rule})")
    finite = c["omega0_estimate"][np.isfinite(c["omega0_estimate"])]
    if finite.size:
        lo, hi = np.percentile(finite, [1, 99])
        a.set_ylim(min(lo, np.nanmin(c["omega0_used"])) * 0.9, max(hi, np.nanmax(c["omega0_used"])) * 1.1)
    a.set_ylabel("omega0 [rad/s]")
    a.set_title(titles["fig4"])
    a.legend(loc="lower right", fontsize=8)

    a = ax[0, 1]
    tip = c["theta_t_true"] if np.isfinite(c["theta_t_true"]).all() else c["theta_t"]
    a.plot(t, c["theta_t_ref"], color="k", lw=1, label="reference theta_t*")
    a.plot(t, tip, color="C0", label="tip theta_t (adaptive)" if adapt else "tip theta_t (fixed omega0)")
    a.plot(t, c["theta_m"], color="C1", lw=0.8, alpha=0.7, label="motor theta_m")
    a.set_ylabel("angle [rad]")
    a.set_title(titles["fig5"])
    a.legend(loc="lower right", fontsize=8)

    a = ax[1, 0]
    a.plot(t, c["theta_t_ref"], color="k", lw=1, label="reference")
    a.plot(t, tip, color="C0", label="adaptive" if adapt else "fixed omega0")
    if comparison is not None:
        ct = comparison
        label = f"fixed omega0 = {result.config.controller.omega0_initial:g}"
        a.plot(ct["t"], ct["theta_t_true"], color="C3", label=label)
        n = min(ct["t"].size, t.size)
        if not np.array_equal(ct["theta_t_ref"][:n], c["theta_t_ref"][:n]):  # drawn against its own reference
            a.plot(ct["t"], ct["theta_t_ref"], color="C3", lw=0.8, ls="--", label="its reference")
    a.set_xlabel("t [s]")
    a.set_ylabel("tip angle [rad]")
    a.set_title(titles["fig6"])
    a.legend(loc="lower right", fontsize=8)

    a = ax[1, 1]
    lim = result.config.plant.voltage_limit
    a.plot(t, c["u"], color="C0", lw=0.8)
    a.axhline(lim, color="k", ls="--", lw=0.8)
    a.axhline(-lim, color="k", ls="--", lw=0.8)
    a.set_ylim(-1.15 * lim, 1.15 * lim)
    a.set_xlabel("t [s]")
    a.set_ylabel("u [V]")
    a.set_title(titles["fig7"])

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())

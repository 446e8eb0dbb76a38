"""bench_first_move's figures from the request (``--from-request``): every loop's first move counted from t = 0.

The 1 rad move is requested at t = 0 (``trajectory.start_time``); a loop may start it later (a probe before it,
a hold). Per loop, 4 s runs on the grid of omega0 x seeds x noise: when the move starts, the time from the
request until the true tip stays within 1 % of the target to the run's end, and the integral of |true tip -
requested reference| over the run (flexarm_core/from_request.py), both against the known-omega0 loop moving
at once (true omega0 from the start, adapt off: no identification, no hold), with the same seed; beside
them the own-window figure of the main table (RMS of the true tip minus the loop's own reference over its
move's first 1.5 s) and the largest |u|. Loops whose members can share a batch run on the batch engine
(bit for bit :func:`flexarm_core.simulate`); those with a probe sized to each run's noise
(``trajectory.probe_per_noise``) run singly.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
from first_move_runs import LOOPS, WINDOW, cfg_for, known_overrides, loop_spec, q, run_session  # bench/

from flexarm_core import Config
from flexarm_core.batch import run_batch
from flexarm_core.from_request import abs_error_integral, band_entry_time, requested_reference
from flexarm_core.summary import moves_of
from flexarm_core.trajectory import Hold

RUN_S = 4.0  # s: the move (1 s) and its settling, for the slowest loop's start (1.7 s after a sized probe)
KNOWN = "known"
#: the loops of the issue's table, in its order (``--from-request`` without ``--loops``: every loop)
TABLE_LOOPS = (KNOWN, "defaults", "paper", "early")


def loop_config(name: str, w: float, noise: float) -> Config:
    """Loop ``name`` (:data:`KNOWN` or one of :data:`LOOPS`) on the arm of omega0 ``w`` [rad/s] at ``noise`` x
    the default gauge noise, in a :data:`RUN_S` run."""
    if name == KNOWN:
        return cfg_for(Config(), w, noise, {**known_overrides(w), "run.duration": RUN_S})
    base, extra = loop_spec(name)
    return cfg_for(base, w, noise, {**extra, "run.duration": RUN_S})


def figures(cols: dict[str, np.ndarray], cfg: Config, holds: list[Hold]) -> dict[str, Any]:
    """The first move's figures of one run from its columns (t, theta_t_true, theta_t_ref, u) and holds."""
    t, tip, p = cols["t"], cols["theta_t_true"], cfg.trajectory
    start = moves_of(p, t_last=float(t[-1]), holds=holds)[0].t_start
    requested = requested_reference(p, t)
    own = (t >= start - 1e-9) & (t < start + WINDOW - 1e-9)
    e = (tip - cols["theta_t_ref"])[own]
    return {
        "start": start,
        "band": band_entry_time(t, tip, target=p.amplitude, amplitude=p.amplitude, t_request=p.start_time),
        "integral": abs_error_integral(t, tip, requested, t_request=p.start_time, sample_time=cfg.run.sample_time),
        "rms": float(np.sqrt(np.mean(e * e))),
        "max_u": float(np.max(np.abs(cols["u"]))),
    }


def _holds(events: list[dict[str, Any]]) -> list[Hold]:
    return [Hold(e["move"], e["t"], e["length"], e["base"], e["amplitude"]) for e in events
            if e["type"] == "move_held"]  # fmt: skip


def batch_job(args: tuple[str, tuple[tuple[float, float, int], ...]]) -> list[dict[str, Any]]:
    """Loop ``name`` on every (noise, omega0, seed) case in one batch."""
    name, cases = args
    cfgs = [loop_config(name, w, noise) for noise, w, _ in cases]
    b = run_batch(cfgs, [s for *_, s in cases], record=True)
    out = []
    for j, (noise, w, seed) in enumerate(cases):
        cols = {k: b.columns[k][j] for k in ("t", "theta_t_true", "theta_t_ref", "u")}
        out.append({"loop": name, "noise": noise, "omega0": w, "seed": seed,
                    **figures(cols, cfgs[j], _holds(b.events[j]))})  # fmt: skip
    return out


def single_job(args: tuple[str, float, float, int]) -> list[dict[str, Any]]:
    """Loop ``name`` on one case, :func:`flexarm_core.simulate`'s engine (a probe sized to the run's noise)."""
    name, noise, w, seed = args
    cfg = loop_config(name, w, noise)
    s = run_session(cfg, seed)
    fig = figures(s.result().columns, cfg, list(s.controller.reference.holds))
    return [{"loop": name, "noise": noise, "omega0": w, "seed": seed, **fig}]


def _job(task: tuple[Any, ...]) -> list[dict[str, Any]]:
    return batch_job(task[1:]) if task[0] == "batch" else single_job(task[1:])


def request_rows(loops: tuple[str, ...], omega0: tuple[float, ...], seeds: int, noises: tuple[float, ...],
                 workers: int) -> list[dict[str, Any]]:  # fmt: skip
    """One row per (loop, noise, omega0, seed), the known loop's included."""
    cases = tuple((noise, w, s) for noise in noises for w in omega0 for s in range(seeds))
    tasks: list[tuple[Any, ...]] = []
    for name in (KNOWN, *[n for n in loops if n != KNOWN]):
        if loop_config(name, omega0[0], noises[0]).trajectory.probe_per_noise > 0.0:
            tasks += [("single", name, *c) for c in cases]
        else:
            tasks.append(("batch", name, cases))
    with ProcessPoolExecutor(max_workers=max(1, min(2, workers))) as pool:
        return [row for rows in pool.map(_job, tasks) for row in rows]


def request_table(rows: list[dict[str, Any]], seeds: int) -> list[str]:
    """The section's table: per noise and loop, the figures and their ratios to the known loop (same case)."""
    n_w = len({r["omega0"] for r in rows})
    lines = [
        "### The first move counted from the request",
        "",
        f"The 1 rad move requested at t = 0, {RUN_S:g} s runs,"
        f" {n_w} omega0 from 8 to 30 rad/s x {seeds} seeds, the true tip. Band: the time from the request"
        " until the tip stays within 1 % of the target to the run's end. Integral: of |tip - the move as"
        " requested| (moving at once, no probe or hold) from the request to the run's end. Ratios to the"
        " known-omega0 loop moving at once (true omega0 from the start, adapt off), same seed, median and p95"
        " over omega0 x seeds; the own-window ratio is the main table's (RMS over the loop's own move's"
        " first 1.5 s, against its own reference).",
        "",
        "| noise | loop | move starts [s] median (max) | band from [s] median / p95 | band / known median / p95 |"
        " integral [mrad s] median / p95 | integral / known median / p95 | own-window RMS / known median / p95 |"
        " max abs u [V] max |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    known = {(r["noise"], r["omega0"], r["seed"]): r for r in rows if r["loop"] == KNOWN}
    loops = list(dict.fromkeys(r["loop"] for r in rows))
    for noise in sorted({r["noise"] for r in rows}):
        for name in loops:
            rs = [r for r in rows if r["loop"] == name and r["noise"] == noise]
            ks = [known[(r["noise"], r["omega0"], r["seed"])] for r in rs]
            # a run that never settles in the band counts as the run's length (the figure is then a floor)
            band = [RUN_S if r["band"] is None else r["band"] for r in rs]
            kband = [RUN_S if k["band"] is None else k["band"] for k in ks]
            never = sum(r["band"] is None for r in rs)
            b_ratio = [b / kb for b, kb in zip(band, kband, strict=True)]
            i_ratio = [r["integral"] / k["integral"] for r, k in zip(rs, ks, strict=True)]
            o_ratio = [r["rms"] / k["rms"] for r, k in zip(rs, ks, strict=True)]
            starts = [r["start"] for r in rs]
            lines.append(
                f"| {noise:g}x | {name} | {q(starts, 50):.2f} ({max(starts):.2f}) |"
                f" {q(band, 50):.3f} / {q(band, 95):.3f}{f' ({never} never)' if never else ''} |"
                f" {q(b_ratio, 50):.2f} / {q(b_ratio, 95):.2f} |"
                f" {1e3 * q([r['integral'] for r in rs], 50):.3g} / {1e3 * q([r['integral'] for r in rs], 95):.3g} |"
                f" {q(i_ratio, 50):.3g} / {q(i_ratio, 95):.3g} | {q(o_ratio, 50):.3g} / {q(o_ratio, 95):.3g} |"
                f" {max(r['max_u'] for r in rs):.1f} |"
            )
    return lines


__all__ = ["KNOWN", "LOOPS", "RUN_S", "TABLE_LOOPS", "figures", "loop_config", "request_rows", "request_table"]

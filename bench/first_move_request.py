"""bench_first_move's figures from the request (``--from-request``): every loop's first move counted from t = 0.

The 1 rad move is requested at t = 0 (``trajectory.start_time``) and starts then. Per loop, 4 s runs on the grid
of omega0 x seeds x noise: when the move starts, the time from the request until the true tip stays within 1 %
of the target to the run's end, and the integral of |true tip - requested reference| over the run
(flexarm_core/run/from_request.py), both against the known-omega0 loop (true omega0 from the start, adapt off: no
identification), with the same seed; beside them the own-window figure of the main table (RMS of the true tip
minus the loop's own reference over its move's first 1.5 s) and the largest |u|. Every loop runs on the batch
engine (bit for bit :func:`flexarm_core.simulate`).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
from first_move_payload import NOREPLAN  # bench/
from first_move_runs import NO_SHADOW, WINDOW, cfg_for, known_overrides, loop_spec, q

from flexarm_core import Config, apply_overrides, scenario_config
from flexarm_core.batch import run_batch
from flexarm_core.config.params import TrajectoryParams, tip_mass_from_omega0
from flexarm_core.control.trajectory import RestToRest
from flexarm_core.run.from_request import abs_error_integral, band_entry_time, requested_reference
from flexarm_core.run.known_shadow import shadow_columns
from flexarm_core.run.summary import moves_of

RUN_S = 4.0  # s: the move (1 s) and its settling, for the slowest loop (the paper's arrives by 1 s)
KNOWN = "known"


def loop_config(name: str, w: float, noise: float) -> Config:
    """Loop ``name`` (:data:`KNOWN` or one of :data:`LOOPS`) on the arm of omega0 ``w`` [rad/s] at ``noise`` x
    the default gauge noise, in a :data:`RUN_S` run."""
    if name == KNOWN:
        return cfg_for(Config(), w, noise, {**known_overrides(w), "run.duration": RUN_S})
    base, extra = loop_spec(name)
    return cfg_for(base, w, noise, {**extra, "run.duration": RUN_S})


def figures(cols: dict[str, np.ndarray], cfg: Config) -> dict[str, Any]:
    """The first move's figures of one run from its columns (t, theta_t_true, theta_t_ref, u)."""
    t, tip, p = cols["t"], cols["theta_t_true"], cfg.trajectory
    start = moves_of(p, t_last=float(t[-1]))[0].t_start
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


def batch_job(args: tuple[str, tuple[tuple[float, float, int], ...]]) -> list[dict[str, Any]]:
    """Loop ``name`` on every (noise, omega0, seed) case in one batch."""
    name, cases = args
    cfgs = [loop_config(name, w, noise) for noise, w, _ in cases]
    b = run_batch(cfgs, [s for *_, s in cases], record=True)
    out = []
    for j, (noise, w, seed) in enumerate(cases):
        cols = {k: b.columns[k][j] for k in ("t", "theta_t_true", "theta_t_ref", "u")}
        out.append({"loop": name, "noise": noise, "omega0": w, "seed": seed,
                    **figures(cols, cfgs[j])})  # fmt: skip
    return out


def request_rows(loops: tuple[str, ...], omega0: tuple[float, ...], seeds: int, noises: tuple[float, ...],
                 workers: int) -> list[dict[str, Any]]:  # fmt: skip
    """One row per (loop, noise, omega0, seed), the known loop's included."""
    cases = tuple((noise, w, s) for noise in noises for w in omega0 for s in range(seeds))
    tasks = [(name, cases) for name in (KNOWN, *[n for n in loops if n != KNOWN])]
    with ProcessPoolExecutor(max_workers=max(1, min(2, workers))) as pool:
        return [row for rows in pool.map(batch_job, tasks) for row in rows]


def request_table(rows: list[dict[str, Any]], seeds: int) -> list[str]:
    """The section's table: per noise and loop, the figures and their ratios to the known loop (same case)."""
    n_w = len({r["omega0"] for r in rows})
    lines = [
        "### The first move counted from the request",
        "",
        f"The 1 rad move requested at t = 0, {RUN_S:g} s runs,"
        f" {n_w} omega0 from 8 to 30 rad/s x {seeds} seeds, the true tip. Band: the time from the request"
        " until the tip stays within 1 % of the target to the run's end. Integral: of |tip - the move as"
        " requested| from the request to the run's end. Ratios to the"
        " known-omega0 loop (true omega0 from the start, adapt off), same seed, median and p95"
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
                f" {_pair([r['integral'] for r in rs], 1e3)} | {_pair(i_ratio)} | {_pair(o_ratio)} |"
                f" {max(r['max_u'] for r in rs):.1f} |"
            )
    return lines



# --- the move after a payload change -------------------------------------------------------------------------

#: the payload-change scenario (the defaults: re-plan and provisional retunes) and the same without them
PAYLOAD_LOOPS = ("payload-change", "payload-change, no replan")


def payload_config(name: str, w: float, noise: float, extra: dict[str, object] | None = None) -> Config:
    """The payload-change scenario, the tip mass changed at 3.7 s to the mass of omega0 ``w`` [rad/s] (the main
    table's payload cases), ``noise`` x the default gauge noise; ``name`` one of :data:`PAYLOAD_LOOPS`."""
    more = NOREPLAN if name == PAYLOAD_LOOPS[1] else {}
    return apply_overrides(scenario_config("payload-change"), {
        "payload.new_tip_mass": tip_mass_from_omega0(w),
        "sensors.torque_noise_std": noise * Config().sensors.torque_noise_std, **NO_SHADOW, **more, **(extra or {}),
    })  # fmt: skip


def judged_move(p: TrajectoryParams, change: float) -> tuple[int, float]:
    """The first move requested at or after ``change`` [s] and its request [s] (its start on the schedule)."""
    ref = RestToRest(p)
    for i in range(p.moves):
        if ref.move_start(i) >= change - 1e-9:
            return i, ref.move_start(i)
    raise ValueError(f"no move is requested after the change at {change:g} s")


def payload_known(args: tuple[Config, int, np.ndarray, float]) -> dict[str, np.ndarray]:
    """The yardstick of one payload case: the known-omega0 loop (the truth from the start, retuned to it at the
    change's sample)."""
    cfg, seed, omega0_true, until = args
    return shadow_columns(cfg, seed, omega0_true, until=until)


def payload_rows(omega0: tuple[float, ...], seeds: int, noises: tuple[float, ...],
                 workers: int) -> list[dict[str, Any]]:  # fmt: skip
    """Per loop of :data:`PAYLOAD_LOOPS` and case: the judged move's figures from its request, the known loop's."""
    cases = [(noise, w, s) for noise in noises for w in omega0 for s in range(seeds)]
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=max(1, min(2, workers))) as pool:
        for name in PAYLOAD_LOOPS:
            base = payload_config(name, omega0[0], noises[0])
            change = base.payload.change_time
            assert change is not None
            i, request = judged_move(base.trajectory, change)
            # the judged move the last one, the run RUN_S past its request: the tip stays at its target
            extra: dict[str, object] = {"trajectory.moves": i + 1, "run.duration": round(request + RUN_S, 6)}
            cfgs = [payload_config(name, w, noise, extra) for noise, w, _ in cases]
            b = run_batch(cfgs, [s for *_, s in cases], record=True)
            tasks = [(cfgs[k], cases[k][2], b.columns["omega0_true"][k], cfgs[k].run.duration)
                     for k in range(len(cases))]  # fmt: skip
            knowns = list(pool.map(payload_known, tasks))
            for k, (noise, w, seed) in enumerate(cases):
                cols = {c: b.columns[c][k] for c in ("t", "theta_t_true", "theta_t_ref", "u")}
                out = {"loop": name, "noise": noise, "omega0": w, "seed": seed, "move": i, "request": request}
                run = move_figures(cols, cfgs[k], i, request)
                known = move_figures(knowns[k], cfgs[k], i, request)
                rows.append({**out, **run, **{"known_" + key: v for key, v in known.items()}})
    return rows


def move_figures(cols: dict[str, np.ndarray], cfg: Config, i: int, request: float) -> dict[str, Any]:
    """Move ``i``'s figures from its ``request`` [s]: its start, band entry, the integral against the move as
    requested, the largest |u| from the request on."""
    t, tip, p = cols["t"], cols["theta_t_true"], cfg.trajectory
    start = moves_of(p, t_last=float(t[-1]))[i].t_start
    target = 0.0 if i % 2 else p.amplitude
    requested = requested_reference(p, t)
    return {
        "start": start,
        "band": band_entry_time(t, tip, target=target, amplitude=p.amplitude, t_request=request),
        "integral": abs_error_integral(t, tip, requested, t_request=request, sample_time=cfg.run.sample_time),
        "max_u": float(np.max(np.abs(cols["u"][t >= request - 1e-9]))),
    }


def _fmt(x: float) -> str:
    return f"{x:.0f}" if abs(x) >= 100.0 else f"{x:.3g}"


def _pair(xs: list[float], scale: float = 1.0) -> str:
    """'median / p95' of ``xs`` x ``scale``."""
    return f"{_fmt(scale * q(xs, 50))} / {_fmt(scale * q(xs, 95))}"


def payload_request_table(rows: list[dict[str, Any]], seeds: int) -> list[str]:
    """The payload-change move's figures from its request, against the known loop of the same case."""
    n_w = len({r["omega0"] for r in rows})
    lines = [
        "The move after the payload change (the payload-change scenario: the tip mass goes from 27.7 g to that of"
        f" each omega0 at 3.7 s; {n_w} omega0 from 8 to 30 rad/s x {seeds} seeds): the first move requested after"
        f" the change, made the run's last one, judged from its request (its start on the schedule) to {RUN_S:g} s"
        " later. Yardstick: the known-omega0 loop (the truth from the start, retuned to it at the change's sample,"
        " the same seed). Move starts: after the request; max |u| from the request on.",
        "",
        "| noise | loop | judged move | move starts after the request [s] median (max) | band from [s] median / p95 |"
        " band / known median / p95 | integral [mrad s] median / p95 | integral / known median / p95 |"
        " max abs u [V] max (known) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for noise in sorted({r["noise"] for r in rows}):
        for name in PAYLOAD_LOOPS:
            rs = [r for r in rows if r["loop"] == name and r["noise"] == noise]
            if not rs:
                continue
            band = [RUN_S if r["band"] is None else r["band"] for r in rs]
            never = sum(r["band"] is None for r in rs)
            kband = [RUN_S if r["known_band"] is None else r["known_band"] for r in rs]
            b_ratio = [b / kb for b, kb in zip(band, kband, strict=True)]
            i_ratio = [r["integral"] / r["known_integral"] for r in rs]
            wait = [r["start"] - r["request"] for r in rs]
            moves = ", ".join(str(m) for m in sorted({r["move"] for r in rs}))
            lines.append(
                f"| {noise:g}x | {name} | {moves} | {q(wait, 50):.2f} ({max(wait):.2f}) |"
                f" {q(band, 50):.3f} / {q(band, 95):.3f}{f' ({never} never)' if never else ''} |"
                f" {q(b_ratio, 50):.2f} / {q(b_ratio, 95):.2f} |"
                f" {_pair([r['integral'] for r in rs], 1e3)} | {_pair(i_ratio)} |"
                f" {max(r['max_u'] for r in rs):.1f} ({max(r['known_max_u'] for r in rs):.1f}) |"
            )
            lines.append(
                f"| {noise:g}x | known ({name}) | | 0.00 | {q(kband, 50):.3f} / {q(kband, 95):.3f} | 1 |"
                f" {_pair([r['known_integral'] for r in rs], 1e3)} | 1 | |"
            )
    return lines

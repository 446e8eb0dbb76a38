"""bench_first_move's figures from the request (``--from-request``): every loop's first move counted from t = 0.

The 1 rad move is requested at t = 0 (``trajectory.start_time``); a loop may start it later (a probe before it,
a hold). Per loop, 4 s runs on the grid of omega0 x seeds x noise: when the move starts, the time from the
request until the true tip stays within 1 % of the target to the run's end, and the integral of |true tip -
requested reference| over the run (flexarm_core/run/from_request.py), both against the known-omega0 loop moving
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
from first_move_payload import NOHOLD  # bench/
from first_move_runs import NO_SHADOW, REPLAN, WINDOW, cfg_for, known_overrides, loop_spec, q, run_session

from flexarm_core import Config, apply_overrides, scenario_config
from flexarm_core.batch import run_batch
from flexarm_core.config.params import TrajectoryParams, tip_mass_from_omega0
from flexarm_core.control.trajectory import Hold, RestToRest
from flexarm_core.run.from_request import abs_error_integral, band_entry_time, requested_reference
from flexarm_core.run.known_shadow import shadow_columns
from flexarm_core.run.summary import moves_of

RUN_S = 4.0  # s: the move (1 s) and its settling, for the slowest loop's start (1.7 s after a sized probe)
KNOWN = "known"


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


def batchable(cfg: Config) -> bool:
    """Whether the batch engine models ``cfg`` (no probe sized per run: flexarm_core.batch.check_batch)."""
    return cfg.trajectory.probe_per_noise == 0.0


class SingleRuns:
    """The :class:`flexarm_core.batch.BatchResult` fields the payload rows read, from single sessions."""

    def __init__(self, runs: list[tuple[list[dict[str, Any]], dict[str, np.ndarray]]]) -> None:
        self.events = [ev for ev, _ in runs]
        self.columns = {k: [cols[k] for _, cols in runs] for k in runs[0][1]}


def _single(args: tuple[Config, int]) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    s = run_session(*args)
    return s.result().events, s.result().columns


def run_all(cfgs: list[Config], seeds: list[int], pool: ProcessPoolExecutor) -> Any:
    """``run_batch(cfgs, seeds, record=True)``, or single sessions in ``pool`` where the batch does not model it."""
    if batchable(cfgs[0]):
        return run_batch(cfgs, seeds, record=True)
    return SingleRuns(list(pool.map(_single, zip(cfgs, seeds, strict=True))))


def request_rows(loops: tuple[str, ...], omega0: tuple[float, ...], seeds: int, noises: tuple[float, ...],
                 workers: int) -> list[dict[str, Any]]:  # fmt: skip
    """One row per (loop, noise, omega0, seed), the known loop's included."""
    cases = tuple((noise, w, s) for noise in noises for w in omega0 for s in range(seeds))
    tasks: list[tuple[Any, ...]] = []
    for name in (KNOWN, *[n for n in loops if n != KNOWN]):
        if not batchable(loop_config(name, omega0[0], noises[0])):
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
                f" {_pair([r['integral'] for r in rs], 1e3)} | {_pair(i_ratio)} | {_pair(o_ratio)} |"
                f" {max(r['max_u'] for r in rs):.1f} |"
            )
    return lines



# --- the move after a payload change -------------------------------------------------------------------------

#: the payload-change scenario (its moves held while omega0 is not identified), the same without holds, and
#: that with the re-plan and provisional retunes (first_move_runs.REPLAN)
PAYLOAD_LOOPS = ("payload-change", "payload-change, no hold", "payload-change, no hold, replan")


def payload_config(name: str, w: float, noise: float, extra: dict[str, object] | None = None) -> Config:
    """The payload-change scenario, the tip mass changed at 3.7 s to the mass of omega0 ``w`` [rad/s] (the main
    table's payload cases), ``noise`` x the default gauge noise; ``name`` one of :data:`PAYLOAD_LOOPS`."""
    more = {**NOHOLD, **(REPLAN if name == PAYLOAD_LOOPS[2] else {})} if name != PAYLOAD_LOOPS[0] else {}
    return apply_overrides(scenario_config("payload-change"), {
        "payload.new_tip_mass": tip_mass_from_omega0(w),
        "sensors.torque_noise_std": noise * Config().sensors.torque_noise_std, **NO_SHADOW, **more, **(extra or {}),
    })  # fmt: skip


def judged_move(p: TrajectoryParams, holds: list[Hold], change: float) -> tuple[int, float]:
    """The first move requested at or after ``change`` [s] and its request [s]: its start on the run's schedule
    with the holds of the moves before it (not its own)."""
    for i in range(p.moves):
        ref = RestToRest(p)
        for h in holds:
            if h.move < i:
                ref.insert(h)
        if ref.move_start(i) >= change - 1e-9:
            return i, ref.move_start(i)
    raise ValueError(f"no move is requested after the change at {change:g} s")


def payload_known(args: tuple[Config, int, np.ndarray, float, list[Hold]]) -> dict[str, np.ndarray]:
    """The yardstick of one payload case: the known-omega0 loop (the truth from the start, retuned to it at the
    change's sample) with the run's holds before the judged move, moving at once from its request."""
    cfg, seed, omega0_true, until, holds = args
    return shadow_columns(cfg, seed, omega0_true, until=until, holds=holds)


def payload_rows(omega0: tuple[float, ...], seeds: int, noises: tuple[float, ...],
                 workers: int) -> list[dict[str, Any]]:  # fmt: skip
    """Per loop of :data:`PAYLOAD_LOOPS` and case: the judged move's figures from its request, the known loop's."""
    cases = [(noise, w, s) for noise in noises for w in omega0 for s in range(seeds)]
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=max(1, min(2, workers))) as pool:
        for name in PAYLOAD_LOOPS:
            cfgs = [payload_config(name, w, noise) for noise, w, _ in cases]
            first = run_all(cfgs, [s for *_, s in cases], pool)  # the schedule up to the judged move
            change = cfgs[0].payload.change_time
            assert change is not None
            judged = [judged_move(cfgs[0].trajectory, _holds(ev), change) for ev in first.events]
            # the judged move the last one, the run RUN_S past its request: the tip stays at its target
            groups: dict[tuple[int, float], list[int]] = {}
            for j, key in enumerate(judged):
                groups.setdefault(key, []).append(j)
            for (i, request), members in groups.items():
                extra: dict[str, object] = {"trajectory.moves": i + 1, "run.duration": round(request + RUN_S, 6)}
                cfg_j = [payload_config(name, cases[j][1], cases[j][0], extra) for j in members]
                b = run_all(cfg_j, [cases[j][2] for j in members], pool)
                tasks = []
                for k, j in enumerate(members):
                    before = [h for h in _holds(b.events[k]) if h.move < i]
                    tasks.append((cfg_j[k], cases[j][2], b.columns["omega0_true"][k], cfg_j[k].run.duration, before))
                knowns = list(pool.map(payload_known, tasks))
                for k, j in enumerate(members):
                    cols = {c: b.columns[c][k] for c in ("t", "theta_t_true", "theta_t_ref", "u")}
                    holds = _holds(b.events[k])
                    out = {"loop": name, "noise": cases[j][0], "omega0": cases[j][1], "seed": cases[j][2], "move": i,
                           "request": request}  # fmt: skip
                    run = move_figures(cols, cfg_j[k], holds, i, request, tasks[k][4])
                    known = move_figures(knowns[k], cfg_j[k], tasks[k][4], i, request, tasks[k][4])
                    rows.append({**out, **run, **{"known_" + key: v for key, v in known.items()}})
    return rows


def move_figures(cols: dict[str, np.ndarray], cfg: Config, holds: list[Hold], i: int, request: float,
                 before: list[Hold]) -> dict[str, Any]:  # fmt: skip
    """Move ``i``'s figures from its ``request`` [s]: its start, band entry, the integral against the move as
    requested (the holds ``before`` it kept), the largest |u| from the request on."""
    t, tip, p = cols["t"], cols["theta_t_true"], cfg.trajectory
    start = moves_of(p, t_last=float(t[-1]), holds=holds)[i].t_start
    target = 0.0 if i % 2 else p.amplitude
    requested = requested_reference(p, t, holds=before)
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
        " the change, made the run's last one, judged from its request (its start on the run's schedule with"
        f" the holds of the moves before it) to {RUN_S:g} s later. Yardstick: the known-omega0 loop (the truth"
        " from the start, retuned to it at the change's sample, the same seed, the run's earlier holds) moving"
        " at once at the request. Move starts: after the request; max |u| from the request on.",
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

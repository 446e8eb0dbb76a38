"""bench_first_move's payload change: the first move after it against its known-omega0 shadow, and where the
error comes from (``--payload-breakdown``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from first_move_runs import NO_SHADOW, WINDOW, move_rms, q, run_session, window_rms  # bench/

from flexarm_core import Config, RunSession, apply_overrides, scenario_config
from flexarm_core.config.params import tip_mass_from_omega0
from flexarm_core.run.known_shadow import shadow_columns

#: the payload-change scenario (moves at 0, 1.5, 3 and 4.5 s, the change at 3.7 s in move 2) without the re-plan and
#: the provisional retunes: the error built under the old omega0 recovered at the outer pole
NOREPLAN: dict[str, object] = {"controller.replan": False, "controller.provisional_start": 0.0}


def payload_run(cfg: Config, seed: int) -> tuple[RunSession, dict[str, np.ndarray], int]:
    """The payload-change run of ``cfg``, its known-omega0 shadow and the index of the first move starting after
    the change. The shadow (known_shadow.shadow_columns) knows the truth from the start, is retuned to it at the
    change's sample and has the same sensor noise."""
    s = run_session(apply_overrides(cfg, NO_SHADOW), seed)
    r = s.result()
    c = r.columns
    known = shadow_columns(cfg, seed, c["omega0_true"], until=float(c["t"][-1]) + cfg.run.sample_time)
    change = cfg.payload.change_time
    assert change is not None
    index = next(m["move"] for m in r.summary["moves"] if m["t_start"] >= change - 1e-9)
    return s, known, index


def payload_case(args: tuple[float, int, tuple[tuple[str, Any], ...]]) -> dict[str, Any]:
    """The payload-change run of (omega0, seed, --set overrides) at 1x noise against its known-omega0 shadow."""
    w, seed, extra = args
    pc = apply_overrides(scenario_config("payload-change"),
                         {"payload.new_tip_mass": tip_mass_from_omega0(w), **dict(extra)})  # fmt: skip
    ad, ck, index = payload_run(pc, seed)
    r = ad.result()
    c, change = r.columns, pc.payload.change_time
    assert change is not None
    t2 = r.summary["moves"][index]["t_start"]
    k2 = int(np.searchsorted(c["t"], t2 - 1e-9))
    det = [e["t"] for e in r.events if e["type"] == "residual_mismatch" and e["t"] >= change]
    ups = [e["t"] for e in r.events if e["type"] == "omega0_update" and e["t"] >= change]
    rk, (ra, pre) = window_rms(ck, t2), move_rms(ad, index)
    if not det and not ups:
        case = "A never detected"
    elif not ups or ups[0] >= t2 + WINDOW:
        case = "D no update by the end of the move's window"
    else:
        case = "B updated before the move" if ups[0] <= t2 else "C updated during the move"
    return {"case": case, "omega0": w, "ratio": ra / rk, "pre": pre, "det": det[0] - change if det else None,
            "up": ups[0] if ups else None, "off": abs(float(c["omega0_used"][k2]) / w - 1.0),
            "e2": abs(float(c["theta_t_true"][k2] - c["theta_t_ref"][k2])),
            "e2k": abs(float(ck["theta_t_true"][k2] - ck["theta_t_ref"][k2]))}  # fmt: skip


def payload_table(rows: list[dict[str, Any]]) -> list[str]:
    ratio = [r["ratio"] for r in rows]
    lines = [f"Payload change, the first move after it, 1x noise, {len(rows)} runs: ratio median"
             f" {q(ratio, 50):.1f}, p95"
             f" {q(ratio, 95):.1f}", "",
             "| case | runs | omega0 [rad/s] | ratio median [min, max] | detected after the change [s] median |"
             " update [s] median | omega0 in use at the move's start off (median) | tip error at its start: adaptive /"
             " known [mrad] median | pre-update share median |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for case in sorted({r["case"] for r in rows}):
        rs = [r for r in rows if r["case"] == case]
        ra = [r["ratio"] for r in rs]
        det = [r["det"] for r in rs if r["det"] is not None]
        ups = [r["up"] for r in rs if r["up"] is not None]
        ws = ", ".join(f"{w:g}" for w in sorted({r["omega0"] for r in rs}))
        lines.append(f"| {case} | {len(rs)} | {ws} | {q(ra, 50):.1f} [{min(ra):.1f}, {max(ra):.1f}] |"
                     f" {q(det, 50):.3f} | {q(ups, 50):.3f} | {100 * q([r['off'] for r in rs], 50):.2f} % |"
                     f" {1e3 * q([r['e2'] for r in rs], 50):.3g} / {1e3 * q([r['e2k'] for r in rs], 50):.3g} |"
                     f" {q([r['pre'] for r in rs], 50):.2f} |")  # fmt: skip
    return lines

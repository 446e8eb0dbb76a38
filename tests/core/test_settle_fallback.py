"""The freeze's fallback of the settle rule: a fast link mode's estimate is judged over whole periods (issue 9).

Above ~50 rad/s the algebraic candidate ripples at harmonics of omega0 by more than the 0.2 % settle
tolerance and its denominator crosses zero every half period, so the plain rule (25 consecutive good
candidates within 0.2 %) rarely held: the identification failed "not settled" at Delta, the controller
kept its guess and the residual monitor fired again (bench_trust on today's main: 0.56 spurious
re-identifications per run at 1x noise, all at the light end of the tip-mass range). At the freeze,
where the plain rule failed, the mean of the candidates over the last period of the link mode is
accepted if it agrees with the mean over the period before
(:func:`flexarm_core.supervisor.period_average_fallback`), and then passes the band and the fit.
"""

from __future__ import annotations

import math

from flexarm_core import apply_overrides, omega0_from_tip_mass, scenario_config, simulate
from flexarm_core.supervisor import period_average_fallback

OFF = 0.02  # "more than 2 % off the truth": the error issue 9 forbids in an accepted estimate
TS = 0.002  # s, the default sample time


def test_a_light_arm_is_identified_once_and_right() -> None:
    # bench_trust's run 5 of the algebraic 1x cell without a payload change (tip mass 5 of 200 log-spaced
    # over the range, omega0 73.3 rad/s, seed 5). Today's main: "not settled" at the freeze, and again at
    # every re-identification the residual monitor fired.
    m = 0.001 * 1000.0 ** (5 / 199)
    cfg = apply_overrides(scenario_config("payload-change"), {
        "plant.tip_mass": m, "sensors.torque_noise_std": 1e-5, "run.duration": 10.0, "payload.change_time": None,
        "run.known_shadow_max": 0.0,
    })  # fmt: skip
    s = simulate(cfg, seed=5).summary
    truth = omega0_from_tip_mass(m, stiffness=cfg.plant.stiffness, length=cfg.plant.length)
    first = s["identifications"][0]
    assert first["accepted"], first
    assert abs(first["omega0_estimate"] / truth - 1.0) <= OFF
    assert [d["reason"] for d in s["identifications"]] == ["start"]  # no re-identification without a change


def _ripple(mean: float, n: int, *, amplitude: float) -> list[float]:
    """``n`` candidates [rad/s] rippling by ``amplitude`` (relative) at the 2nd harmonic of omega0 = mean."""
    return [mean * (1.0 + amplitude * math.sin(2.0 * mean * TS * k)) for k in range(n)]


def test_whole_periods_null_the_ripple_and_a_drift_is_refused() -> None:
    w = 75.0  # rad/s: a period of 2 pi / (75 * 0.002) = 42 samples
    flat = _ripple(w, 125, amplitude=0.005)  # +-0.5 %: the plain rule's 0.2 % fails on any 25 samples
    mean = period_average_fallback(flat, flat[-1], sample_time=TS, tolerance=0.002)
    # the boxcar over one period (42 samples, not an exact period of the 2nd harmonic: 2 pi / 0.3 = 20.9
    # samples) leaves a residue of at most amplitude / (2 * 42 * 0.15) ~ 0.04 % of the mean
    assert abs(mean / w - 1.0) < 5e-4
    drifting = [v * (1.0 + 0.01 * k / 125) for k, v in enumerate(flat)]  # +1 % over the window
    mean = period_average_fallback(drifting, drifting[-1], sample_time=TS, tolerance=0.002)
    assert math.isnan(mean)  # two consecutive periods 0.34 % apart: not settled
    # ill-conditioned candidates are skipped, but a period with fewer than half good ones has no mean
    holes = [math.nan if k % 2 else v for k, v in enumerate(flat)]
    assert not math.isnan(period_average_fallback(holes, flat[-1], sample_time=TS, tolerance=0.002))
    empty = [math.nan if k % 3 else v for k, v in enumerate(flat)]
    assert math.isnan(period_average_fallback(empty, flat[-1], sample_time=TS, tolerance=0.002))
    # a slow mode (2.5 rad/s: a period of 1257 samples) has no two periods in the window: no fallback
    assert math.isnan(period_average_fallback(flat, 2.5, sample_time=TS, tolerance=0.002))

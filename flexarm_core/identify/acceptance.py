"""Whether an identified omega0 may be handed to the controller: one rule for every method and path.

Estimators produce candidates only; these functions decide, for a single run
(:class:`flexarm_core.identify.estimator.Omega0Estimator`) and for a batch
(the same class with ``size=B``) alike. They take floats or
numpy arrays of shape (B,) (only comparisons, arithmetic, ``&``/``|`` and
``np.where``), so the batch engine applies the same code to all its members.

An identification is accepted (:func:`verdict`) only if all six hold:

excited
    the coupling torque low-passed by F(s) carried energy over the whole
    window: its RMS is at least ``estimator.min_excitation`` (:func:`excited`).
    A peak would let a window that starts at the end of a move pass.
plausible
    the candidate at the freeze lies in :func:`omega0_band`, the omega0 that
    the ``plant.tip_mass`` range of PARAM_SPECS allows with the plant's
    stiffness and length (:func:`plausible`);
settled
    the settle rule held over the whole last ``settle_window`` before the
    freeze, from the estimator's own candidates (:func:`settled`); there is
    no fallback to an older value;
precise
    the window's data determine omega0 to ``estimator.max_sd`` (relative
    standard deviation) or better: the link fit's spread from the strain
    gauge's noise measured over the window (:mod:`flexarm_core.identify.precision`);
    a settled estimate can still be off by its data's noise;
recent
    the data of the last ``estimator.residual_window`` do not contradict the
    candidate (:func:`flexarm_core.identify.running_fit.contradicts`, the residual
    monitor's own test: its threshold and significance): a window whose arm
    changed before its end (a payload change) fits the arm before the change;
    on the heaviest arms at 5x noise such estimates, 26 % off, were accepted
    0.2 s after the change (bench/RESULTS.md, Trust); nor doubt it: while they
    miss its omega0^2 by more than ``estimator.fit_tolerance`` at
    ``estimator.hold_significance`` standard errors, the acceptance is held
    (the window goes on) until they contradict it or agree again: 20-46 ms
    after a change the monitor's test cannot tell yet, and estimates of the arm
    before it, 40 % off, were accepted there;
fits
    the candidate explains the window's measured data: it agrees with the
    least-squares fit of the link equation ``(F xi)'' = omega0^2 (n/c) F Gamma_coup``
    over the window (:func:`fits`, :mod:`flexarm_core.identify.residual`), so it also
    explains them at least as well as an omega0 in use that is off.

Otherwise the identification ends ``failed`` with the first reason that
failed, in the order above, and the controller keeps its omega0.

With ``estimator.acceptance`` false (the paper's rule) none of these is
judged, nor the estimator's conditioning: the candidate at the freeze is
taken as it is, unless it is no positive number or lies beyond
:func:`acceptance_off_band` (a sampled loop cannot use it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from types import MappingProxyType
from typing import Any, TypeVar

import numpy as np

from flexarm_core.config.params import PARAM_SPECS, EstimatorParams, omega0_from_tip_mass

F = TypeVar("F", float, np.ndarray)
Mask = bool | np.ndarray  # a condition per member: bool for a single run, a (B,) bool array for a batch

# An accepted estimate may be off by the accuracy issue 9 asks of it (2 %); without this margin a true
# omega0 at an end of the tip-mass range would be refused whenever the estimate fell on the outer side.
BAND_MARGIN = 0.02
#: the band's top stays this fraction of the Nyquist frequency pi/Ts below it (omega0_band)
NYQUIST_FRACTION = 0.9


class Verdict(IntEnum):
    """The outcome of judging a candidate (small ints so the batch engine stores them in an array)."""

    CONTINUE = 0  # keep identifying
    ACCEPT = 1
    NO_EXCITATION = 2
    IMPLAUSIBLE = 3
    NOT_SETTLED = 4
    WORSE_FIT = 5
    RUN_ENDED = 6  # closed by the end of the run (never returned by :func:`verdict`)
    RESTARTED = 7  # closed by a new identification (never returned by :func:`verdict`)
    IMPRECISE = 8
    CHANGED = 9  # the latest data contradict the candidate (the arm changed during the window)


def omega0_range(*, stiffness: float, length: float) -> tuple[float, float]:
    """The omega0 [rad/s] the ``plant.tip_mass`` range allows for stiffness c [N m] and length L [m] (eq 5)."""
    spec = PARAM_SPECS["plant.tip_mass"]
    assert spec.low is not None and spec.high is not None
    lo = omega0_from_tip_mass(spec.high, stiffness=stiffness, length=length)
    hi = omega0_from_tip_mass(spec.low, stiffness=stiffness, length=length)
    return lo, hi


def omega0_band(*, stiffness: float, length: float, sample_time: float | None = None) -> tuple[float, float]:
    """The plausible band [rad/s]: :func:`omega0_range` widened by :data:`BAND_MARGIN` on each side.

    With ``sample_time`` [s] the top is also capped at :data:`NYQUIST_FRACTION` of pi/Ts: a sampled
    loop cannot see a link mode beyond Nyquist, and the pole-placement design of the link model is
    singular at omega0 Ts = 2 pi, so no such estimate may ever be accepted (feasibility.py refuses
    such a guess or arm up front)."""
    lo, hi = omega0_range(stiffness=stiffness, length=length)
    hi = hi * (1.0 + BAND_MARGIN)
    if sample_time is not None:
        hi = min(hi, NYQUIST_FRACTION * math.pi / sample_time)
    return lo * (1.0 - BAND_MARGIN), hi


def acceptance_off_band(sample_time: float) -> tuple[float, float]:
    """The band [rad/s] with ``estimator.acceptance`` false (the paper's rule: the quotient at Delta as it is):
    any positive omega0 up to :data:`NYQUIST_FRACTION` of pi/Ts, the most a sampled loop can use."""
    return 0.0, NYQUIST_FRACTION * math.pi / sample_time


def plausible(value: F, lo: float, hi: float) -> F:
    """``lo <= value <= hi`` [rad/s]; False for NaN (an ill-conditioned candidate)."""
    return (value >= lo) & (value <= hi)


def settled(lowest: F, highest: F, *, tolerance: float) -> F:
    """The settle rule on the extremes [rad/s] of the last window's candidates: spread within ``tolerance`` of the mean.

    The caller checks that the window is full and that every candidate in it was plausible.
    """
    return (highest - lowest) <= tolerance * 0.5 * (highest + lowest)


def excitation_rms(sum_phi_sq: F, samples: int | np.ndarray, *, c_over_n: float) -> F:
    """RMS [N m] over the window of ``F Gamma_coup`` from the sum of ``phi^2 = ((n/c) F Gamma_coup)^2`` [rad^2]."""
    return c_over_n * (sum_phi_sq / _at_least_one(samples)) ** 0.5


def excited(sum_phi_sq: F, samples: int | np.ndarray, *, c_over_n: float, threshold: float) -> F:
    """The window carried enough energy: :func:`excitation_rms` at least ``threshold`` [N m] (0 = always).

    Compared in mean squares (no square root), so floats and arrays round alike.
    """
    return c_over_n * c_over_n * sum_phi_sq >= threshold * threshold * _at_least_one(samples)


def _at_least_one(samples: Any) -> Any:
    """``max(samples, 1)``; per member for the batch engine's (B,) counts (members restart apart)."""
    return np.maximum(samples, 1) if isinstance(samples, np.ndarray) else max(samples, 1)


def fits(candidate: F, sum_ap: F, sum_pp: F, *, tolerance: float) -> F:
    """The candidate omega0 [rad/s] explains the window's measured data: omega0^2 within ``tolerance`` of its fit.

    With ``a = (F xi)''`` [rad/s^2] and ``phi = (n/c) F Gamma_coup`` [rad] over the window,
    ``sum_ap = sum a phi`` and ``sum_pp = sum phi^2``, the squared residual of the link
    equation is ``J(w) = J_min + (w^2 sum_pp - sum_ap)^2 / sum_pp``, least at
    ``w^2 = sum_ap / sum_pp``. The candidate fits when ``|candidate^2 sum_pp - sum_ap| <=
    tolerance sum_ap``. This is stronger than "at least as well as the omega0 in use", which
    it implies whenever the omega0 in use is off by more than the tolerance (and when it is
    not, the two are equal up to the noise): the weaker rule let svf-ls replace a guess of 9
    by 3.61 rad/s for a true 2.53, because 3.61 fits better than 9. No division, so floats
    and arrays alike; False where the window has no fit (``sum_ap <= 0``). ``tolerance`` 0
    turns the check off (True everywhere), as 0 does for min_excitation and max_sd.
    """
    miss = abs(candidate * candidate * sum_pp - sum_ap)
    return (tolerance <= 0.0) | ((sum_ap > 0.0) & (miss <= tolerance * sum_ap))


def verdict(
    *,
    final: bool,
    early_update: Mask,
    excited: Mask,
    plausible: Mask,
    settled: Mask,
    precise: Mask,
    recent: Mask,
    fits: Mask,
    doubted: Mask,
) -> np.ndarray:
    """:class:`Verdict` codes (int8; 0-d for scalar inputs) for candidates judged now.

    ``final``: Delta (and its settle extension) is over, so the identification ends now either way;
    before it an identification ends only when ``early_update`` (an early update, or past Delta in
    the extension), and only when accepted or when the latest data contradict a candidate that passes
    the rest (``CHANGED``: the window is spoiled, whatever comes after); where they only ``doubted`` it,
    it goes on (at the end: ``CHANGED``). The inputs are the
    six conditions of the module docstring, as booleans (scalars or arrays of one shape).
    """
    ok = excited & plausible & settled & precise & recent & fits & (doubted ^ True)
    if not final:
        # a candidate that passes all but the latest data ends the window at once: the arm changed in it,
        # and waiting would only let the data fall quiet (the running fit then judges nothing) and pass
        changed = excited & plausible & settled & precise & ~np.asarray(recent, dtype=bool)
        code = np.where(ok, Verdict.ACCEPT, np.where(changed, Verdict.CHANGED, Verdict.CONTINUE))
        return np.where(early_update, code, Verdict.CONTINUE).astype(np.int8)
    why = np.where(
        excited,
        np.where(
            plausible,
            np.where(
                settled,
                np.where(precise, np.where(recent & (doubted ^ True), Verdict.WORSE_FIT, Verdict.CHANGED),
                         Verdict.IMPRECISE),
                Verdict.NOT_SETTLED,
            ),
            Verdict.IMPLAUSIBLE,
        ),
        Verdict.NO_EXCITATION,
    )
    return np.where(ok, Verdict.ACCEPT, why).astype(np.int8)


@dataclass(frozen=True)
class Judged:
    """What a failed identification's reason quotes (:func:`explain`): the limits it was judged by
    (``params``) and its window's figures.

    ``value`` [rad/s]: the candidate at the end (NaN: none); ``band`` [rad/s]: the plausible band;
    ``excitation`` [N m]: the window's RMS of ``F Gamma_coup``; ``least_squares`` [rad/s]: the window's
    fit of the link equation; ``sd``: its relative standard deviation; ``in_use`` [rad/s]: the omega0
    the controller keeps (NaN: none); ``recent``: what the latest data say, in words.
    """

    params: EstimatorParams
    value: float
    band: tuple[float, float]
    excitation: float = math.nan
    least_squares: float = math.nan
    sd: float = math.nan
    in_use: float = math.nan
    recent: str = ""


#: each failure's words, formatted with ``j`` the :class:`Judged` and ``stays`` the omega0 in use's clause
#: (:data:`_TOO_EARLY` and :data:`_NO_CANDIDATE` are IMPLAUSIBLE's other two cases)
_REASONS: Mapping[Verdict, str] = MappingProxyType({
    Verdict.NO_EXCITATION: "insufficient excitation: the coupling torque low-passed by F(s) had an RMS of"
    " {j.excitation:.3g} N m over the window, below estimator.min_excitation = {j.params.min_excitation:g} N m"
    " (did the arm move?)",
    Verdict.IMPLAUSIBLE: "the estimate {j.value:.4g} rad/s is outside the plausible band [{j.band[0]:.3g},"
    " {j.band[1]:.3g}] rad/s (the omega0 that the plant.tip_mass range allows with this stiffness and length)",
    Verdict.NOT_SETTLED: "the estimate did not settle: it must stay within {j.params.settle_tolerance:.2%} over the"
    " last {j.params.settle_window:g} s before the freeze; it was {j.value:.4g} rad/s at the freeze",
    Verdict.IMPRECISE: "the data do not determine omega0 well enough: the window's fit of the link equation is"
    " uncertain by {j.sd:.2%} (one standard deviation, from the strain gauge's noise measured over the window),"
    " more than estimator.max_sd = {j.params.max_sd:.2%}; the estimate was {j.value:.4g} rad/s (more motion or"
    " less noise gives a more precise window)",
    Verdict.CHANGED: "the latest data contradict the estimate {j.value:.4g} rad/s: {j.recent}; the arm changed"
    " during the window (a payload change?), so the window's estimate is not the arm's now{stays}",
    Verdict.WORSE_FIT: "the estimate {j.value:.4g} rad/s does not explain the window's data: a least-squares fit of"
    " the link equation over the window gives {j.least_squares:.4g} rad/s (allowed: omega0^2 within"
    " estimator.fit_tolerance = {j.params.fit_tolerance:g}){stays}",
    Verdict.RUN_ENDED: "the run ended before the identification finished",
    Verdict.RESTARTED: "a new identification was started before this one finished",
})  # fmt: skip
_TOO_EARLY = "no estimate before the freeze: estimator.min_time is not shorter than estimator.delta"
_NO_CANDIDATE = (
    "no plausible estimate at the freeze: the estimator's quotient was ill-conditioned or negative"
    " (a zero crossing of its filtered signals, or data that do not fit the link model)"
)


def explain(code: Verdict, judged: Judged) -> str:
    """The reason of a failed identification in words a user can act on (units: rad/s, N m, s)."""
    if code not in _REASONS:
        raise ValueError(f"{code!r} is not a failure")
    if code is Verdict.IMPLAUSIBLE:
        lo, hi = judged.band
        if lo <= judged.value <= hi:  # plausible, but too early (estimator.min_time >= Delta)
            return _TOO_EARLY
        if judged.value != judged.value:  # NaN
            return _NO_CANDIDATE
    in_use = judged.in_use
    stays = "" if in_use != in_use else f"; the omega0 in use ({in_use:.4g} rad/s) stays"
    return _REASONS[code].format(j=judged, stays=stays)

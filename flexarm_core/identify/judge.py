"""One sample of an identification's judging: the one definition for the single run and the batch engine.

:class:`flexarm_core.identify.estimator.Omega0Estimator` (floats for one run, (B,) arrays for a batch) calls
these steps, in this order, on every sample of an open identification; it keeps only the sums of
the window's fit.

1.-3. :func:`screen`, one call: the method's omega0^2 as an omega0 [rad/s], NaN where none; the
   ``estimator.min_time`` gate and the plausible band (admitted); whether an identification may end
   now (``may_accept``: an early update, or Delta reached) and whether it must (``final``: Delta and
   its settle extension over); then the :class:`SettleRing` takes the candidates admitted, restarts
   on any other, and says whether the last ``settle_window``'s have settled;
4. :func:`fit_spread` and :func:`decide`: the verdict (:func:`flexarm_core.identify.acceptance.verdict`)
   on the six conditions,
   from the window's fit and its spread; with ``estimator.acceptance`` false (the paper's rule)
   only the band of :func:`flexarm_core.identify.acceptance.acceptance_off_band` and the gates apply;
5. :func:`failure_reason`: a failed identification's reason in words.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from flexarm_core.config.params import EstimatorParams
from flexarm_core.identify.acceptance import (
    Judged,
    Verdict,
    acceptance_off_band,
    excitation_rms,
    explain,
    fits,
    plausible,
    settled,
    verdict,
)
from flexarm_core.identify.precision import FitNoise, fit_variance, precise, relative_sd
from flexarm_core.lanes import select, sqrt


class Limits(NamedTuple):
    """What :func:`screen` compares with, fixed for a run (:func:`limits`): the band [rad/s], ``min_time`` and the
    two ends of the window [s] (Delta and Delta + ``settle_extension``, less 1e-9 Ts), and ``early_update``."""

    lo: float
    hi: float
    min_time: float
    accept_from: float
    final_from: float
    early_update: bool


def limits(params: EstimatorParams, *, band: tuple[float, float], sample_time: float) -> Limits:
    """The :class:`Limits` of ``params`` with the plausible ``band`` [rad/s] at sample time ``sample_time`` [s]: the
    plant's band with ``acceptance``, else :func:`~flexarm_core.identify.acceptance.acceptance_off_band`. The 1e-9
    Ts margin absorbs the rounding of ``t - t_start``."""
    p = params
    lo, hi = band if p.acceptance else acceptance_off_band(sample_time)
    return Limits(lo, hi, p.min_time, p.delta - 1e-9 * sample_time,
                  p.delta + p.settle_extension - 1e-9 * sample_time, p.early_update)  # fmt: skip


def screen(omega0_sq: Any, conditioned: Any, tau: Any, limits: Limits, checks: bool) -> tuple[Any, Any, Any, Any]:
    """Steps 1-3 at ``tau`` [s] since the restart: ``(value, admitted, may_accept, final)``. One call, positional:
    every identifying sample makes it, and a Python call costs there about what its arithmetic does.

    ``value`` [rad/s]: omega0 of the method's ``omega0_sq`` [rad^2/s^2] where it is positive and, with ``checks``
    (``estimator.acceptance``), well ``conditioned``; else NaN. ``admitted``: ``value`` counts, past ``min_time``
    and in the band of ``limits`` (False for NaN). ``may_accept``: before Delta only an early update may end the
    identification (accepted); from Delta to Delta + ``settle_extension`` any sample that passes ends it;
    ``final``: at the end of that the verdict is final either way.
    """
    ok = (conditioned | (not checks)) & (omega0_sq > 0.0)
    if ok.__class__ is bool:  # one run: no call
        value = math.sqrt(omega0_sq) if ok else math.nan
    else:
        value = select(ok, sqrt(select(ok, omega0_sq, 1.0)), math.nan)
    lo, hi, min_time, accept_from, final_from, early_update = limits
    good = (tau >= min_time) & plausible(value, lo, hi)
    return value, good, (tau >= accept_from) | early_update, tau >= final_from


class SettleRing:
    """The admitted candidates [rad/s] of the last ``n`` samples (``settle_window``): one run's, or B members'.

    One run keeps a list of n floats, a batch a (B, n) array with a slot per member (members restart
    apart); the rule is the same: a candidate not admitted empties the ring, and the window has
    settled once it is full and its extremes pass :func:`flexarm_core.identify.acceptance.settled`.
    """

    def __init__(self, n: int, size: int | None = None, *, tolerance: float) -> None:
        self.n, self.tolerance = n, tolerance
        self.values: Any = [0.0] * n if size is None else np.zeros((size, n))
        self.pos: Any = 0 if size is None else np.zeros(size, dtype=np.intp)
        self.count: Any = 0 if size is None else np.zeros(size, dtype=np.intp)
        # one run: the extremes of the ring's candidates, kept as they are pushed (a min() and a max() of n
        # floats cost ~1.3 us a sample at n = 25); a batch takes them from its (B, n) array where it judges
        self.lowest = self.highest = 0.0

    def restart(self, members: Any = True) -> None:
        """Empty the ring (of ``members``, a (B,) mask, for a batch)."""
        if self.values.__class__ is list:
            self.count = 0
        else:
            self.count[members] = 0

    def push(self, value: Any, good: Any, bad: Any, running: Any) -> Any:
        """Take the candidates ``value`` where ``good`` (:func:`screen`'s admitted); empty the ring where ``bad``
        (identifying, not admitted); members neither (not identifying) keep theirs. Returns whether the last ``n``
        candidates of the members ``running`` settled within ``tolerance`` (a bool or a (B,) mask): one call."""
        n = self.n
        if self.values.__class__ is list:
            if good:
                values, pos, count = self.values, self.pos, self.count
                old, values[pos] = values[pos], value
                if count == 0:
                    self.lowest = self.highest = value
                else:  # an extreme that leaves a full ring is searched again among the rest (candidates: no NaN)
                    lo, hi = self.lowest, self.highest
                    full = count == n
                    self.lowest = min(values) if full and old == lo and value > lo else (value if value < lo else lo)
                    self.highest = max(values) if full and old == hi and value < hi else (value if value > hi else hi)
                count += 1
                self.pos, self.count = (pos + 1) % n, n if n < count else count  # min(count, n)
            elif bad:
                self.count = 0
            return bool(running) and self.count >= n and settled(self.lowest, self.highest, tolerance=self.tolerance)
        g = np.flatnonzero(good)
        pos = self.pos[g]
        self.values[g, pos] = value[g]
        self.pos[g] = (pos + 1) % n
        self.count[g] = np.minimum(self.count[g] + 1, n)
        self.count[bad] = 0
        steady, tolerance = np.zeros_like(running), self.tolerance
        full = np.flatnonzero(running & (self.count >= self.n))
        if full.size:
            r = self.values[full]
            steady[full] = settled(r.min(axis=1), r.max(axis=1), tolerance=tolerance)
        return steady


def gates(tau: Any, limits: Limits) -> tuple[Any, Any]:
    """(``may_accept``, ``final``) at ``tau`` [s] since the restart: before Delta only an early update may end
    it (accepted); from Delta to Delta + ``settle_extension`` any sample that passes ends it; at the end of
    that the verdict is final either way (:func:`limits`). Positional (every identifying sample calls it)."""
    return (tau >= limits.accept_from) | limits.early_update, tau >= limits.final_from


def decide(
    *, params: EstimatorParams, final: Any, may_accept: Any, good: Any, steady: Any, value: Any, sum_ap: Any,
    sum_pp: Any, variance: Any, w_sq: Any, excited: Any, contradicted: Any, doubted: Any,
) -> np.ndarray:  # fmt: skip
    """The :class:`~flexarm_core.identify.acceptance.Verdict` codes (int8; 0-d for one run)
    of the candidates judged now.

    ``good``: :func:`admitted`; ``steady``: settled over the last ``settle_window``; ``sum_ap``, ``sum_pp``:
    the window's projected fit sums; ``variance``, ``w_sq``: its spread (:mod:`flexarm_core.identify.precision`);
    ``excited``: the window's energy; ``contradicted``: the latest data contradict ``value``; ``doubted``: they
    doubt it (:func:`flexarm_core.identify.running_fit.contradicts`). With ``acceptance`` false the last five are
    not judged (pass anything).
    """
    p = params
    if p.acceptance:
        precision = precise(variance, w_sq, limit=p.max_sd)
        fit = fits(value, sum_ap, sum_pp, tolerance=p.fit_tolerance)
        recent = contradicted ^ True
    else:
        excited = precision = fit = recent = True
        doubted = False
    cond = {"early_update": may_accept, "excited": excited, "plausible": good, "settled": steady,
            "precise": precision, "recent": recent, "fits": fit, "doubted": doubted}  # fmt: skip
    if final.__class__ is not np.ndarray:
        return verdict(final=bool(final), **cond)
    return np.where(final, verdict(final=True, **cond), verdict(final=False, **cond)).astype(np.int8)


def fit_spread(noise: FitNoise, *, samples: Any, sum_ap: Any, sum_pp: Any, n_over_c: float) -> tuple[Any, Any]:
    """``(var(w^2), w^2)`` [rad^4/s^4, rad^2/s^2] of the window's link fit from its projected sums ``sum_ap``,
    ``sum_pp`` (LinkFit.projected) and the noise measured over it (``samples`` since the restart,
    :mod:`flexarm_core.identify.precision`); (NaN, 0) where there is no fit."""
    has = (sum_pp > 0.0) & (sum_ap > 0.0)
    if has is False:
        return math.nan, 0.0
    if has is True:
        w_sq = sum_ap / sum_pp
        return fit_variance(noise, samples=samples, w_sq=w_sq, s_pp=sum_pp, n_over_c=n_over_c), w_sq
    with np.errstate(divide="ignore", invalid="ignore"):  # members without a fit: NaN, as for one run
        w_sq = np.where(has, sum_ap / sum_pp, 0.0)
        variance = fit_variance(noise, samples=samples, w_sq=w_sq, s_pp=sum_pp, n_over_c=n_over_c)
    return np.where(has, variance, np.nan), w_sq


def failure_reason(
    code: Verdict, *, params: EstimatorParams, value: float, band: tuple[float, float], sum_ap: float,
    sum_pp: float, samples: int, c_over_n: float, variance: float, w_sq: float, in_use: float, recent: str,
) -> str:  # fmt: skip
    """The reason of one identification that ended with ``code`` on the candidate ``value`` [rad/s], from its
    window's fit sums and spread (:func:`fit_spread`), ``in_use`` [rad/s] and the latest data's words."""
    least_squares = math.sqrt(sum_ap / sum_pp) if sum_pp > 0.0 and sum_ap > 0.0 else math.nan
    excitation = float(excitation_rms(max(sum_pp, 0.0), samples, c_over_n=c_over_n))
    sd = float(relative_sd(variance, w_sq)) if w_sq > 0.0 else math.nan
    return explain(code, Judged(params=params, value=value, band=band, excitation=excitation,
                                least_squares=least_squares, sd=sd, in_use=in_use, recent=recent))  # fmt: skip

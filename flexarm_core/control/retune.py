"""Bumpless retuning of the two GPI loops (issue 9, finding 3).

A retune (a new omega0 from the estimator, or new poles) swaps the outer
loop's gains and the feedforward (23) ``theta_m* = theta_t*''/omega0^2 +
theta_t*``, and for new poles the inner loop's. Swapped raw ("none", the
paper's), the new gains act on the current error and state: in paper-exp1
theta_m_ref steps by ~0.014 rad at the update and the inner loop's a2 = 795
V/rad turns that into an ~11 V demand, clipped at 10 V.

``reinit`` (the classic bumpless-transfer rule): at the switch the new law's
state is solved for so its output equals the old law's at that sample, the
outer ``x`` so that ``theta_m_ref`` (feedforward and feedback together) is
continuous, the inner integrator ``w1`` so that the inner output is. The
offset put into ``x`` then decays with the loop's own dynamics (1/g2 = 33 ms
at a = 10 rad/s), the one in ``w1`` with the inner closed loop's.

``ramp``: the coefficients (and 1/omega0^2) go linearly from old to new over
``ramp_periods`` periods, the states untouched; the step per period is the
raw step divided by ``ramp_periods``.

The rules are one definition on one run's (or one batch member's) floats: :func:`request` at a retune,
:func:`outer_step` and :func:`inner_step` at each period's law until the retune is done; the controller
calls them for its run, the batch engine (:mod:`flexarm_core.batch.law`) for each member retuning, with the
same bits.
"""

from __future__ import annotations

from dataclasses import dataclass

from flexarm_core.control.gpi import InnerDiscrete, InnerGPI, OuterDiscrete

RETUNE_MODES = ("reinit", "ramp", "none")


def outer_law(iw2: float, d: float, c: float, x: float, e: float, r2: float) -> float:
    """``theta_m_ref - theta_t*`` [rad] of the outer law (23) + (28) at one sample."""
    return iw2 * r2 + (d * e + c * x)


def outer_reinit_x(y: float, iw2: float, d: float, c: float, e: float, r2: float) -> float:
    """The state ``x`` for which the law (iw2, d, c) outputs ``y`` at error ``e``, reference accel. ``r2``."""
    return (y - iw2 * r2 - d * e) / c


def inner_reinit_w1(u: float, ctl: InnerDiscrete, e: float, w2: float) -> float:
    """The integrator ``w1`` for which the inner law ``ctl`` outputs ``u`` [V] at error ``e`` with ``w2``."""
    return (u - ctl.d * e - ctl.r2 * w2) / ctl.r1


def blend(old: float, new: float, frac: float) -> float:
    """``old`` moved the fraction ``frac`` (0..1) of the way to ``new``."""
    return old + (new - old) * frac


@dataclass
class PendingRetune:
    """A retune to apply at the next sample's control law (the error and reference are known only there).

    ``outer``/``inner``: the new discrete coefficients (None: unchanged);
    ``iw2``: the new 1/omega0^2 [s^2]. For a ramp, ``old_*`` hold where it
    started and ``k`` counts the periods done.
    """

    outer: OuterDiscrete
    inner: InnerDiscrete | None
    iw2: float
    old_outer: OuterDiscrete | None = None
    old_inner: InnerDiscrete | None = None
    old_iw2: float = 0.0
    k: int = 0


def blend_outer(old: OuterDiscrete, new: OuterDiscrete, frac: float) -> OuterDiscrete:
    """Output coefficients blended, dynamics (ad, bd) already the new ones."""
    return OuterDiscrete(d=blend(old.d, new.d, frac), c=blend(old.c, new.c, frac), ad=new.ad, bd=new.bd)


def blend_inner(old: InnerDiscrete, new: InnerDiscrete, frac: float) -> InnerDiscrete:
    return InnerDiscrete(
        d=blend(old.d, new.d, frac), r1=blend(old.r1, new.r1, frac), r2=blend(old.r2, new.r2, frac),
        ad=new.ad, bd=new.bd, h=new.h,
    )  # fmt: skip


def request(mode: str, pending: PendingRetune | None, *, outer: OuterDiscrete, inner: InnerDiscrete | None,
            iw2: float, old_outer: OuterDiscrete, old_inner: InnerDiscrete | None,
            old_iw2: float) -> PendingRetune | None:  # fmt: skip
    """The retune to the new ``outer`` (``inner``: None, unchanged) and 1/omega0^2 ``iw2`` [s^2], from the law in
    use (``old_*``), replacing ``pending``; None for ``mode`` ``none``: the caller swaps the coefficients at once
    (the paper's raw swap, states untouched). A pole change still pending keeps its inner loop."""
    if mode == "none":
        return None
    if pending is not None and inner is None:
        inner = pending.inner
    return PendingRetune(outer=outer, inner=inner, iw2=iw2, old_outer=old_outer, old_inner=old_inner, old_iw2=old_iw2)


def outer_step(pending: PendingRetune, mode: str, periods: int, coefs: OuterDiscrete, iw2: float, x: float,
               e: float, r2: float) -> tuple[OuterDiscrete, float, float]:  # fmt: skip
    """The outer coefficients, 1/omega0^2 [s^2] and state ``x`` to run this period's law with, from those in use
    (``coefs``, ``iw2``, ``x``) at this sample's error ``e`` [rad] and reference acceleration ``r2`` [rad/s^2]."""
    if mode == "reinit":
        y = outer_law(iw2, coefs.d, coefs.c, x, e, r2)  # what the old law outputs now
        new = pending.outer
        return new, pending.iw2, outer_reinit_x(y, pending.iw2, new.d, new.c, e, r2)
    frac = min(1.0, pending.k / max(1, periods))
    if frac >= 1.0:
        return pending.outer, pending.iw2, x
    assert pending.old_outer is not None
    return blend_outer(pending.old_outer, pending.outer, frac), blend(pending.old_iw2, pending.iw2, frac), x


def inner_step(pending: PendingRetune, mode: str, periods: int, inner: InnerGPI, e: float) -> bool:
    """The pending retune's inner part applied to ``inner`` at its error ``e`` [rad] (where it has one), after
    :func:`outer_step` in the same period; True when the retune is done."""
    new = pending.inner
    if mode == "reinit":
        if new is not None:
            u = inner.output(e)
            inner.set_gains(inner.gains, new)
            inner.w1 = inner_reinit_w1(u, new, e, inner.w2)
        return True
    frac = min(1.0, pending.k / max(1, periods))
    if new is not None:
        assert pending.old_inner is not None
        inner.set_gains(inner.gains, blend_inner(pending.old_inner, new, frac) if frac < 1.0 else new)
    pending.k += 1
    return frac >= 1.0

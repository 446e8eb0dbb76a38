"""The arm's sample step (:class:`flexarm_core.arm.plant.ArmPlant`) as scalar code compiled with numba.

One definition for the single run, the loop process and the batch engine: :func:`step` advances one
arm one sample, :func:`step_batch` loops over the members of a batch calling it inside the compiled
code. Compiled without fastmath, every operation is an IEEE double operation in the order written
(no fused multiply-adds, no reassociation), so the interpreted function (``step.py_func``) gives the
same bits (tests/core/test_plant_kernel.py).

Imported lazily (by ``ArmPlant``): numba and the load of the compiled code (``cache=True``, in
``__pycache__``) cost ~0.5 s in a fresh process, which ``flexarm --help`` must not pay and the loop
process pays in its warm-up.

A table ``tab`` (S + 3, 24), float64, holds one arm cut into S friction sub-steps per sample
(``plant.SUBSTEPS``; the kernel reads S from the table's shape):

- rows ``m`` = 0..S: the exact step over ``m`` sub-steps: ZOH ``phi`` (16, row-major), ``gamma`` (4),
  the link's own step while the motor sticks ``(c, s/w, -w s, c)`` (4); row S is the whole sample;
- row S + 1: ``M`` (16, row-major), then ``A`` [rad/(V s^2)], ``k_c`` [1/s^2], ``f_c`` [rad/s^2], the
  sub-step ``h`` [s];
- row S + 2: ``M`` with the motor held (rows 0 and 1 zero) (16).
"""

from __future__ import annotations

import math

from numba import njit

COLUMNS = 24
_A, _KC, _FC, _H = 16, 17, 18, 19  # columns of the constants row

#: one arm, one sample: (tab, theta_m, omega_m, theta_t, omega_t, stuck, voltage) -> ((x), stuck)
STEP_SIGNATURE = (
    "Tuple((UniTuple(float64, 4), boolean))(float64[:, ::1], float64, float64, float64, float64, boolean, float64)"
)
#: a batch: (tabs (U, rows, 24), uid (B,), x (4, B) in place, stuck (B,) in place, voltage (B,))
BATCH_SIGNATURE = "void(float64[:, :, ::1], intp[::1], float64[:, ::1], boolean[::1], float64[::1])"


@njit(cache=True)
def _advance(tab, m, x0, x1, x2, x3, drive):
    """Exact step over ``m`` sub-steps slipping under ``drive`` (friction included) [rad/s^2]."""
    p = tab[m]
    return (
        p[0] * x0 + p[1] * x1 + p[2] * x2 + p[3] * x3 + p[16] * drive,
        p[4] * x0 + p[5] * x1 + p[6] * x2 + p[7] * x3 + p[17] * drive,
        p[8] * x0 + p[9] * x1 + p[10] * x2 + p[11] * x3 + p[18] * drive,
        p[12] * x0 + p[13] * x1 + p[14] * x2 + p[15] * x3 + p[19] * drive,
    )


@njit(cache=True)
def _advance_stuck(tab, m, x0, x1, x2, x3):
    """Exact step over ``m`` sub-steps with the motor held: the link swings about theta_m."""
    p = tab[m]
    rel = x2 - x0
    return (x0, 0.0, x0 + p[20] * rel + p[21] * x3, p[22] * rel + p[23] * x3)


@njit(cache=True)
def _taylor_step(m, x0, x1, x2, x3, drive, tau):
    """State after ``tau`` [s] under ``x' = M x + e2 drive`` (``m``: M row-major): Taylor series to tau^5.

    For ``tau`` up to one sub-step ``|M tau| < 0.06`` (omega0 <= 30 rad/s) and the truncation is below
    1e-8 relative: 1e-9 rad, far below the encoder step.
    """
    d0 = m[0] * x0 + m[1] * x1 + m[2] * x2 + m[3] * x3
    d1 = m[4] * x0 + m[5] * x1 + m[6] * x2 + m[7] * x3 + drive
    d2 = m[8] * x0 + m[9] * x1 + m[10] * x2 + m[11] * x3
    d3 = m[12] * x0 + m[13] * x1 + m[14] * x2 + m[15] * x3
    t0, t1, t2, t3 = tau * d0, tau * d1, tau * d2, tau * d3
    o0, o1, o2, o3 = x0 + t0, x1 + t1, x2 + t2, x3 + t3
    for k in range(2, 6):
        f = tau / float(k)
        t0, t1, t2, t3 = (
            f * (m[0] * t0 + m[1] * t1 + m[2] * t2 + m[3] * t3),
            f * (m[4] * t0 + m[5] * t1 + m[6] * t2 + m[7] * t3),
            f * (m[8] * t0 + m[9] * t1 + m[10] * t2 + m[11] * t3),
            f * (m[12] * t0 + m[13] * t1 + m[14] * t2 + m[15] * t3),
        )
        o0, o1, o2, o3 = o0 + t0, o1 + t1, o2 + t2, o3 + t3
    return o0, o1, o2, o3


@njit(cache=True)
def _reversal_time(m, x0, x1, x2, x3, drive, h):
    """Time [s] within ``[0, h]`` at which the motor velocity ``x1`` reaches zero.

    Root nearest zero of ``w + a t + j t^2 / 2`` (the velocity's Taylor series); the next term moves it
    by ``|w(3) t^3 / 6 a|``, about 1e-13 s over a 62.5 us sub-step.
    """
    acc = m[4] * x0 + m[5] * x1 + m[6] * x2 + m[7] * x3 + drive
    d3 = m[12] * x0 + m[13] * x1 + m[14] * x2 + m[15] * x3
    jerk = m[4] * x1 + m[5] * acc + m[6] * x3 + m[7] * d3
    disc = acc * acc - 2.0 * jerk * x1
    root = math.sqrt(disc if disc > 0.0 else 0.0)
    den = acc + (root if acc > 0.0 else -root)
    tau = -2.0 * x1 / den if den != 0.0 else h
    return h if tau > h else (0.0 if tau < 0.0 else tau)


@njit(cache=True)
def _through_reversal(tab, x0, x1, x2, x3, drive, d):
    """The one sub-step from ``x`` in which the velocity reaches zero: slip (drive ``d``) up to the
    crossing, decide the mode there (Karnopp), go on in it for the rest of the sub-step."""
    c = tab[tab.shape[0] - 2]
    kc, fc, h = c[_KC], c[_FC], c[_H]
    tau = _reversal_time(c, x0, x1, x2, x3, d, h)
    a0, _, a2, a3 = _taylor_step(c, x0, x1, x2, x3, d, tau)
    net = drive - kc * (a0 - a2)
    if abs(net) <= fc:
        return _taylor_step(tab[tab.shape[0] - 1], a0, 0.0, a2, a3, 0.0, h - tau), True
    return _taylor_step(c, a0, 0.0, a2, a3, drive - fc * (1.0 if net > 0.0 else -1.0), h - tau), False


@njit(cache=True)
def _segment(tab, x0, x1, x2, x3, stuck, drive, left):
    """Advance as far as the current friction mode holds, at most ``left`` sub-steps.

    Returns ``(x, stuck, sub-steps used)``. The mode (stuck, or slipping with a fixed sign) is tried over
    all that is left; if it breaks, bisection finds the sub-step where it first breaks (one event per
    sample assumed: the link's period is ~0.4 s), the state advances exactly to the start of that
    sub-step, and the sub-step itself resolves the event. The bisection computes only what the mode's
    test reads, by the same expressions as the full step (the same floats).
    """
    c = tab[tab.shape[0] - 2]
    kc, fc = c[_KC], c[_FC]
    if stuck or x1 == 0.0:
        f = drive - kc * (x0 - x2)
        if abs(f) <= fc:
            e = _advance_stuck(tab, left, x0, x1, x2, x3)
            if abs(drive - kc * (e[0] - e[2])) <= fc:
                return e, True, left
            rel, lo, hi = x2 - x0, 0, left  # holds at lo, fails at hi
            while hi - lo > 1:
                mid = (lo + hi) // 2
                p = tab[mid]
                if abs(drive - kc * (x0 - (x0 + p[20] * rel + p[21] * x3))) <= fc:
                    lo = mid
                else:
                    hi = mid
            y = _advance_stuck(tab, lo, x0, x1, x2, x3) if lo else (x0, x1, x2, x3)
            return _advance_stuck(tab, 1, y[0], y[1], y[2], y[3]), False, lo + 1  # breakaway in this sub-step
        sign = 1.0 if f > 0.0 else -1.0
    else:
        sign = 1.0 if x1 > 0.0 else -1.0
    d = drive - fc * sign
    e = _advance(tab, left, x0, x1, x2, x3, d)
    if e[1] * sign > 0.0:
        return e, False, left
    lo, hi = 0, left
    while hi - lo > 1:
        mid = (lo + hi) // 2
        p = tab[mid]
        if (p[4] * x0 + p[5] * x1 + p[6] * x2 + p[7] * x3 + p[17] * d) * sign > 0.0:
            lo = mid
        else:
            hi = mid
    y = _advance(tab, lo, x0, x1, x2, x3, d) if lo else (x0, x1, x2, x3)
    z, held = _through_reversal(tab, y[0], y[1], y[2], y[3], drive, d)
    return z, held, lo + 1


@njit(STEP_SIGNATURE, cache=True)
def step(tab, x0, x1, x2, x3, stuck, voltage):
    """One arm, one sample with ``voltage`` [V] held: ``((theta_m, omega_m, theta_t, omega_t), stuck)``.

    Coulomb friction is piecewise constant: while the motor's velocity keeps its sign over the whole
    sample the step is exact (one table row); else the sample is cut at the sub-step of each event.
    """
    substeps = tab.shape[0] - 3
    c = tab[substeps + 1]
    drive = c[_A] * voltage
    if c[_FC] == 0.0:
        return _advance(tab, substeps, x0, x1, x2, x3, drive), False
    x = (x0, x1, x2, x3)
    left = substeps
    while left:
        x, stuck, used = _segment(tab, x[0], x[1], x[2], x[3], stuck, drive, left)
        left -= used
    return x, stuck


@njit(cache=True)  # compiled at its first call (a batch's): a single run never calls it
def step_batch(tabs, uid, x, stuck, voltage):
    """Every member ``i`` one sample: :func:`step` on ``tabs[uid[i]]``; ``x`` (4, B) and ``stuck`` (B,)
    are updated in place."""
    for i in range(x.shape[1]):
        y, s = step(tabs[uid[i]], x[0, i], x[1, i], x[2, i], x[3, i], stuck[i], voltage[i])
        x[0, i], x[1, i], x[2, i], x[3, i] = y
        stuck[i] = s


#: :func:`step`'s compiled code called without the dispatcher's type resolution (its one signature:
#: the arguments are converted to it), 0.37 against 0.64 us a call on a loaded 2-core machine; with
#: NUMBA_DISABLE_JIT set, ``step`` is the Python function itself
step_compiled = step.overloads[step.signatures[0]].entry_point if hasattr(step, "overloads") else step  # type: ignore[attr-defined]

"""The loss-of-control detector's sample step (:mod:`flexarm_core.supervise.divergence`) as scalar code compiled
with numba.

One definition for the single run, the loop process and the batch engine: :func:`step` takes one
sample of one run, :func:`step_batch` loops over the members of a batch calling the same code inside
the compiled loop. Compiled without fastmath, every operation is an IEEE double operation in the
order written, so the interpreted functions (``NUMBA_DISABLE_JIT=1``) give the same bits.

Imported lazily (by :class:`flexarm_core.supervise.divergence.DivergenceDetector`): numba stays out of
``flexarm --help``; the fork server preloads it (server/rt/forkserver_preload.py).

The plan is a float64 array (:data:`PLAN_SIZE`): the ring's ``n`` samples and its newer ``half``, the
bounds of :class:`flexarm_core.config.params.DivergenceParams` and the tenure [s] of the omega0 in use. The
state of one run is a float64 array of :data:`HEAD` + 2 n: the fields below, then the ring of e^2
[rad^2] (n) and of the saturation flags (n, 0.0 or 1.0); a batch's is (B, HEAD + 2 n). Counts are
held as floats: integers below 2^53, exact, and their quotients round as Python's int quotients do.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# the plan's fields
N, HALF, ENABLED, MAX_TIP_ERROR, MAX_SATURATED, TENURE = range(6)
PLAN_SIZE = 6
# the state's fields: next slot, samples seen (saturating at n), samples since the last exact re-sum,
# sums over the window [rad^2] and its newer half, saturated samples in the window, lost (0/1), episodes,
# trigger 1 at the last judged sample (0/1), the omega0 in use [rad/s] since calm_since [s], the last
# omega0 under which control held [rad/s], the window's RMS tip error [rad] and saturated fraction
(SLOT, COUNT, SINCE, SUM_SQ, SUM_NEW, N_SAT, LOST, EPISODES, TRACKING, OMEGA0_NOW, CALM_SINCE, GOOD, RMS,
 FRACTION) = range(14)
HEAD = 14

#: trigger 2's error floor as a fraction of ``max_tip_error``: below it a growing error is noise or chatter
SATURATION_ERROR_FLOOR = 0.1
#: control is regained when the window RMS falls below this fraction of ``max_tip_error``
RECOVERY_FRACTION = 0.5
#: :func:`step`'s return: nothing happened, control newly lost, control regained
NOTHING, LOST_NOW, REGAINED = 0, 1, 2

#: one run, one sample: (plan, state, t, tip_error, saturated, omega0) -> NOTHING | LOST_NOW | REGAINED
STEP_SIGNATURE = "int64(float64[::1], float64[::1], float64, float64, boolean, float64)"
#: a batch: (plan, states (B, L), t, tip_error (B,), saturated (B,), omega0 (B,), stopped (B,), codes (B,) out)
#: -> members with a code other than NOTHING
BATCH_SIGNATURE = (
    "int64(float64[::1], float64[:, ::1], float64, float64[::1], boolean[::1], float64[::1], boolean[::1], int64[::1])"
)
# The helpers' signatures, given so each compiles once: inferred from their calls, fsum_ring compiled twice (a
# literal -1 for ``newest`` and an int64) and take twice (a literal True for ``active`` and a bool). A cold
# cache's import and first calls: 2.2-2.5 s of CPU against 3.4-3.7 s (load 5-6); the same code and speed
_FSUM_SIGNATURE = "float64(float64[::1], int64, int64, int64, int64, float64[::1])"
_RESYNC_SIGNATURE = "void(float64[::1], int64, int64)"
_JUDGE_SIGNATURE = "int64(float64[::1], float64[::1], float64, boolean)"
_TAKE_SIGNATURE = "int64(float64[::1], float64[::1], float64, float64, boolean, float64, boolean)"


@njit(cache=True, inline="always")
def _partial(partials, used, x):
    """Add ``x`` to the non-overlapping ``partials[:used]`` (Shewchuk); returns (used, the non-finite x or 0)."""
    xsave = x
    i = 0
    for j in range(used):
        y = partials[j]
        if abs(x) < abs(y):
            x, y = y, x
        hi = x + y
        lo = y - (hi - x)
        if lo != 0.0:
            partials[i] = lo
            i += 1
        x = hi
    if x != 0.0:
        if not math.isfinite(x):
            if math.isfinite(xsave):
                raise OverflowError("intermediate overflow in fsum")
            return 0, xsave  # an infinity or NaN taken: the partials restart, the caller keeps it apart
        partials[i] = x
        i += 1
    return i, 0.0


@njit(cache=True, inline="always")
def _rounded(partials, used):
    """The correctly rounded sum of ``partials[:used]`` (half-even across partials), as CPython's fsum ends."""
    hi = 0.0
    n = used
    if n > 0:
        n -= 1
        hi = partials[n]
        lo = 0.0
        while n > 0:
            x = hi
            n -= 1
            y = partials[n]
            hi = x + y
            lo = y - (hi - x)
            if lo != 0.0:
                break
        # half-even rounding across partials: the sum's next partial has lo's sign
        if n > 0 and ((lo < 0.0 and partials[n - 1] < 0.0) or (lo > 0.0 and partials[n - 1] > 0.0)):
            y = lo * 2.0
            x = hi + y
            if y == x - hi:
                hi = x
    return hi


@njit(_FSUM_SIGNATURE, cache=True)
def fsum_ring(values, base, n, newest, count, partials):
    """``math.fsum`` of ``count`` entries of the ring ``values[base : base + n]``: from slot ``newest``
    backwards, or (``newest`` < 0) all n in slot order. CPython's algorithm (Shewchuk's partials, rounded
    half-even); ``partials`` is scratch of at least ``count + 1`` (each value adds at most one partial)."""
    used = 0
    special = 0.0
    inf_sum = 0.0
    for k in range(count):
        slot = k if newest < 0 else (newest - k if newest >= k else newest - k + n)
        used, odd = _partial(partials, used, values[base + slot])
        if odd != 0.0 or odd != odd:
            if math.isinf(odd):
                inf_sum += odd
            special += odd
    if special != 0.0 or special != special:
        if math.isnan(inf_sum):
            raise ValueError("-inf + inf in fsum")
        return special
    return _rounded(partials, used)


def fsum(values: np.ndarray) -> float:
    """``math.fsum`` of a float64 array, by :func:`fsum_ring` (for its test)."""
    return float(fsum_ring(values, 0, values.shape[0], -1, values.shape[0], np.empty(values.shape[0] + 1)))


@njit(_RESYNC_SIGNATURE, cache=True)
def _resync(s, n, half):
    """Re-sum the window exactly (:func:`fsum_ring`): running sums drift by rounding; once per window."""
    s[SINCE] = 0.0
    i, count = int(s[SLOT]), int(s[COUNT])
    partials = np.empty(n + 1)
    sat = 0.0
    for k in range(n):
        sat += s[HEAD + n + k]
    s[SUM_SQ] = fsum_ring(s, HEAD, n, -1, n, partials)
    s[SUM_NEW] = fsum_ring(s, HEAD, n, i - 1 if i > 0 else n - 1, min(half, count), partials)  # newest first
    s[N_SAT] = sat


@njit(_JUDGE_SIGNATURE, cache=True)
def _judge(plan, s, tip_error, saturated):
    """The ring and the triggers of :func:`take`: NOTHING, LOST_NOW or REGAINED."""
    n, half = int(plan[N]), int(plan[HALF])
    i = int(s[SLOT])
    ring = HEAD
    sq = tip_error * tip_error
    flag = 1.0 if saturated else 0.0
    mid = i - half if i >= half else i - half + n  # the sample leaving the newer half for the older one
    old_sq, old_sat, leaving = s[ring + i], s[ring + n + i], s[ring + mid]
    s[SUM_SQ] = s[SUM_SQ] + (sq - old_sq)
    s[SUM_NEW] = s[SUM_NEW] + (sq - leaving)  # leaving: 0.0 while the ring fills
    s[N_SAT] = s[N_SAT] + flag - old_sat
    s[ring + i], s[ring + n + i] = sq, flag
    count = s[COUNT]
    if count < n:
        count += 1.0
        s[COUNT] = count
    s[SLOT] = float(i + 1 if i + 1 < n else 0)
    s[SINCE] += 1.0
    if s[SINCE] >= n:
        _resync(s, n, half)
    sum_sq, sum_new = s[SUM_SQ], s[SUM_NEW]
    seen = count if count >= 1.0 else 1.0
    rms = math.sqrt((0.0 if sum_sq < 0.0 else sum_sq) / seen)
    fraction = s[N_SAT] / seen
    s[RMS], s[FRACTION] = rms, fraction
    if plan[ENABLED] == 0.0 or count < n:
        return NOTHING
    bound = plan[MAX_TIP_ERROR]
    # the module docstring's triggers 1 and 2 of flexarm_core.supervise.divergence; where both hold, tracking is
    # reported
    tracking = rms > bound
    grows = sum_new / half > (sum_sq - sum_new) / (n - half)
    saturation = fraction >= plan[MAX_SATURATED] and rms > SATURATION_ERROR_FLOOR * bound and grows
    verdict = tracking or saturation
    lost = s[LOST] != 0.0
    s[TRACKING] = 1.0 if tracking else 0.0
    if verdict and not lost:
        s[LOST] = 1.0
        s[EPISODES] += 1.0
        return LOST_NOW
    if lost and not verdict and rms < RECOVERY_FRACTION * bound:
        s[LOST] = 0.0
        return REGAINED
    return NOTHING


@njit(_TAKE_SIGNATURE, cache=True)
def take(plan, s, t, tip_error, saturated, omega0, active):
    """Take the sample at ``t`` [s] where ``active``: the ring and triggers, then the tenure of ``omega0``.

    A non-finite ``tip_error`` [rad] is a bad read (the backend's watchdog reports it) and is skipped.
    """
    code = NOTHING
    if active and abs(tip_error) < math.inf:
        code = _judge(plan, s, tip_error, saturated)
    if not active:
        return code
    restart = code == REGAINED
    if omega0 != s[OMEGA0_NOW]:  # NaN (no omega0 yet) differs from everything: a new tenure each sample
        s[OMEGA0_NOW] = omega0
        restart = True
    if restart:  # the omega0 in use starts its tenure now
        s[CALM_SINCE] = t
    if t - s[CALM_SINCE] >= plan[TENURE] and code == NOTHING and s[LOST] == 0.0:
        s[GOOD] = omega0
    return code


@njit(STEP_SIGNATURE, cache=True)
def step(plan, s, t, tip_error, saturated, omega0):
    """One run's sample at ``t`` [s]: :func:`take` with the run active."""
    return take(plan, s, t, tip_error, saturated, omega0, True)


@njit(cache=True)  # compiled at its first call (a batch's): a single run never calls it
def step_batch(plan, states, t, tip_error, saturated, omega0, stopped, codes):
    """Every member ``b`` not ``stopped``: :func:`take` on ``states[b]``; ``codes[b]`` its result."""
    happened = 0
    for b in range(states.shape[0]):
        code = take(plan, states[b], t, tip_error[b], saturated[b], omega0[b], not stopped[b])
        codes[b] = code
        if code != NOTHING:
            happened += 1
    return happened


#: :func:`step`'s compiled code called without the dispatcher's type resolution (as plant_kernel.step_compiled);
#: with NUMBA_DISABLE_JIT set, ``step`` is the Python function itself
step_compiled = step.overloads[step.signatures[0]].entry_point if hasattr(step, "overloads") else step  # type: ignore[attr-defined]

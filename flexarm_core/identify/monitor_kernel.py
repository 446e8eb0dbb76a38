"""The residual monitor's rule (:mod:`flexarm_core.identify.monitor`) as scalar code compiled with numba.

One definition for the single run and the batch engine: :func:`judge` judges one run's sample,
:func:`judge_batch` loops over the members of a batch calling the same code inside the compiled loop.
Its inputs are the running fit's verdict on the sample (:mod:`flexarm_core.identify.running_fit`: too little
motion, or the mismatch, the difference and its standard error), its state what the dwell remembers.
Compiled without fastmath, every operation is an IEEE double operation in the order written.

Imported lazily (by :class:`flexarm_core.identify.monitor.ResidualMonitor`): numba stays out of
``flexarm --help``; the fork server preloads it (server/rt/forkserver_preload.py).

The plan is a float64 array (:data:`PLAN_SIZE`): ``estimator.residual_threshold``,
``estimator.residual_significance``, the dwell [samples] and the hysteresis
(:data:`flexarm_core.identify.monitor.RELEASE`). One run's state is a float64 array of :data:`STATE_SIZE`
(the fields below), a batch's (B, STATE_SIZE).
"""

from __future__ import annotations

import math

from numba import njit

# the plan's fields (flexarm_core.identify.monitor.RELEASE: the hysteresis)
THRESHOLD, SIGNIFICANCE, DWELL, RELEASE = range(4)
PLAN_SIZE = 4
# the state's fields: the dwell count [samples], the mismatch w_fit^2 / omega0^2 - 1 and its size in standard
# errors at the last judged sample
COUNT, MISMATCH, Z = range(3)
STATE_SIZE = 3

#: one run: (plan, state, quiet, mismatch, diff, se) -> fired
JUDGE_SIGNATURE = "boolean(float64[::1], float64[::1], boolean, float64, float64, float64)"
#: a batch: (plan, states (B, 3), judged (B,), quiet (B,), mismatch, diff, se (B,), ratio (B,) out,
#: fired (B,) out) -> members fired
BATCH_SIGNATURE = (
    "int64(float64[::1], float64[:, ::1], boolean[::1], boolean[::1], float64[::1], float64[::1], float64[::1],"
    " float64[::1], boolean[::1])"
)


@njit(cache=True)
def rearm(s):
    """Forget the dwell so far (after an identification, or a window without motion)."""
    s[COUNT] = 0.0
    s[MISMATCH] = 0.0
    s[Z] = 0.0


@njit(JUDGE_SIGNATURE, cache=True)
def judge(plan, s, quiet, mismatch, diff, se):
    """Judge one judged sample; True when the mismatch has lasted the dwell.

    ``quiet``: too little motion in the window to judge (the dwell restarts); else ``mismatch`` [1],
    ``diff`` = ``|w_fit^2 - omega0^2|`` [rad^2/s^2] and its standard error ``se`` (0: infinitely many).
    The count goes +1 while ``|mismatch| > threshold`` and ``diff`` is at least ``significance`` standard
    errors, back to 0 once ``|mismatch|`` falls below the plan's RELEASE ``threshold``, else holds.
    """
    if quiet:
        rearm(s)
        return False
    z = diff / se if se > 0.0 else math.inf
    threshold = plan[THRESHOLD]
    size = abs(mismatch)
    count = s[COUNT]
    if size > threshold and z >= plan[SIGNIFICANCE]:
        count += 1.0
    elif size < plan[RELEASE] * threshold:
        count = 0.0
    s[COUNT], s[MISMATCH], s[Z] = count, mismatch, z
    return count >= plan[DWELL]


@njit(cache=True)  # compiled at its first call (a batch's): a single run never calls it
def judge_batch(plan, states, judged, quiet, mismatch, diff, se, ratio, fired):
    """:func:`judge` for every member ``judged``; ``ratio[b]`` the mismatch judged, NaN where none."""
    count = 0
    for b in range(states.shape[0]):
        hit = False
        ratio[b] = math.nan
        if judged[b]:
            hit = judge(plan, states[b], quiet[b], mismatch[b], diff[b], se[b])
            if not quiet[b]:
                ratio[b] = mismatch[b]
        fired[b] = hit
        count += hit
    return count


#: :func:`judge`'s compiled code called without the dispatcher's type resolution (as plant_kernel.step_compiled);
#: with NUMBA_DISABLE_JIT set, ``judge`` is the Python function itself
judge_compiled = judge.overloads[judge.signatures[0]].entry_point if hasattr(judge, "overloads") else judge  # type: ignore[attr-defined]

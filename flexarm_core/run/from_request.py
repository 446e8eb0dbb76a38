"""A move's cost counted from its request: when the tip arrives, and the error against the move as requested.

A move is *requested* when it is due on the schedule (``trajectory.start_time`` for the first); the loop
starts it then. The yardstick is the *requested reference*: the move as scheduled, moving at once
(:func:`requested_reference`). Two figures from the request on:

- :func:`band_entry_time`: the time [s] from the request until the tip stays within a band of the target
  (1 % of the move's amplitude) up to the end of the span judged;
- :func:`abs_error_integral`: the integral of |tip - requested reference| [rad s] over the span, the samples
  held over their sample time (the zero-order hold the loop runs on).

A loop that arrives late pays both; a loop that arrives on time but tracks badly pays the integral.
"""

from __future__ import annotations

import numpy as np

from flexarm_core.config.params import TrajectoryParams
from flexarm_core.control.trajectory import RestToRest

BAND = 0.01  # "within 1 % of the target": a fraction of the move's amplitude


def requested_reference(trajectory: TrajectoryParams, times: np.ndarray) -> np.ndarray:
    """theta_t* [rad] (n,) at ``times`` [s] (n,) of the moves of ``trajectory``, each moving at its request."""
    ref = RestToRest(trajectory)
    return np.array([ref.evaluate(float(t))[0] for t in times])


def band_entry_time(
    t: np.ndarray, tip: np.ndarray, *, target: float, amplitude: float, t_request: float, t_end: float | None = None,
    band: float = BAND,
) -> float | None:
    """Time [s] from ``t_request`` until ``tip`` [rad] stays within ``band`` x |``amplitude``| of ``target`` [rad].

    Judged on the samples of ``t`` [s] (n,) in [t_request, t_end] (default: to the last sample); ``tip`` (n,).
    0 if inside from the request on; None if outside at the last sample judged (it has not arrived) or no
    sample is judged. A NaN tip counts as outside.
    """
    if amplitude == 0.0:
        raise ValueError("band_entry_time: amplitude must be nonzero (the band is a fraction of it)")
    hi = float(t[-1]) if t_end is None else t_end
    sel = (t >= t_request - 1e-9) & (t <= hi + 1e-9)
    ts, x = t[sel], tip[sel]
    if ts.size == 0:
        return None
    inside = np.abs(x - target) <= band * abs(amplitude)  # False for NaN
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return float(ts[first] - t_request)


def abs_error_integral(
    t: np.ndarray, tip: np.ndarray, reference: np.ndarray, *, t_request: float, sample_time: float,
    t_end: float | None = None,
) -> float:
    """Sum of |tip - reference| x ``sample_time`` [rad s] over the samples of ``t`` [s] in [t_request, t_end).

    ``tip``, ``reference`` [rad] (n,); each sample held for ``sample_time`` [s] (the loop's zero-order hold);
    ``t_end`` defaults to one sample past the last. NaN in the span raises ValueError.
    """
    hi = float(t[-1]) + sample_time if t_end is None else t_end
    sel = (t >= t_request - 1e-9) & (t < hi - 1e-9)
    e = np.abs(tip[sel] - reference[sel])
    if not np.isfinite(e).all():
        raise ValueError("abs_error_integral: the tip or the reference is not finite in the span")
    return float(np.sum(e) * sample_time)

"""Geometry of the bent beam, drawn between the motor hub and the tip (pure numpy).

The link is modelled as a massless cantilever clamped in the hub with the load at
its tip (eq (1)): its static deflection under a tip force is
``w(x) = w_L (3 (x/l)^2 - (x/l)^3) / 2``, zero with zero slope at the hub and
``w_L`` at the tip. The shape is drawn in the frame that turns with ``theta_m``,
stretched along the chord so the tip lands exactly at polar angle ``theta_t`` and
radius ``L``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

LINK_LENGTH_M = 0.5  # L, Sec. IV-A
TIP_DISC_DIAMETER_M = 0.090  # Sec. IV-A: "a disc with a diameter of 90 (mm)"
#: Largest drawn deflection angle (rad); beyond it the static shape stops looking like a beam.
MAX_DRAWN_DEFLECTION_RAD = 1.2


def cantilever_profile(s: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Normalised static cantilever deflection ``(3 s^2 - s^3) / 2`` for ``s = x/l`` in [0, 1]:
    0 with zero slope at the clamp, 1 at the tip."""
    s_arr = np.asarray(s, dtype=np.float64)
    return 0.5 * (3.0 * s_arr**2 - s_arr**3)


def drawn_angles(
    theta_m: float, theta_t: float, theta_t_ref: float, *, exaggeration: float = 1.0
) -> tuple[float, float, float]:
    """Hub, tip and reference-tip angles to draw (rad). The tip and the reference are drawn at
    their true angles, so the angle ring under them reads the truth; the deflection
    ``theta_t - theta_m`` is multiplied by ``exaggeration`` (1 = true scale), clipped to
    ±:data:`MAX_DRAWN_DEFLECTION_RAD`, in the beam's bend: the hub is drawn turned back from the
    tip by the magnified deflection, so the beam still leaves it clamped."""
    delta = float(np.clip(exaggeration * (theta_t - theta_m), -MAX_DRAWN_DEFLECTION_RAD, MAX_DRAWN_DEFLECTION_RAD))
    return theta_t - delta, theta_t, theta_t_ref


def beam_points(
    theta_m: float, theta_t: float, *, length_m: float = LINK_LENGTH_M, n_points: int = 33
) -> npt.NDArray[np.float64]:
    """Points along the bent beam in the horizontal plane, shape ``(n_points, 2)`` in m.

    Inputs: hub angle ``theta_m`` and tip angle ``theta_t`` (rad, about the vertical
    axis, hub at the origin). Point 0 is the hub, the last point is the tip at
    ``length_m * (cos theta_t, sin theta_t)``; the tangent at the hub points along
    ``theta_m`` (clamped end).
    """
    if n_points < 2:
        raise ValueError("n_points must be at least 2")
    delta = theta_t - theta_m
    s = np.linspace(0.0, 1.0, n_points)
    # Hub frame: x along the undeflected beam, y across it.
    x_local = s * length_m * np.cos(delta)
    y_local = cantilever_profile(s) * length_m * np.sin(delta)
    c, sn = np.cos(theta_m), np.sin(theta_m)
    return np.column_stack((c * x_local - sn * y_local, sn * x_local + c * y_local))


def chord_frame_points(
    delta: float, *, length_m: float = LINK_LENGTH_M, n_points: int = 33
) -> npt.NDArray[np.float64]:
    """:func:`beam_points` of deflection ``delta = theta_t - theta_m`` (rad) in the *chord frame*:
    x from the hub to the tip, shape ``(n_points, 2)`` in m.

    The last point is ``(length_m, 0)`` for every ``delta`` (exactly: the tip lies at radius L in
    :func:`beam_points`); the tangent at the hub points at ``-delta``. Turned by ``theta_t`` about
    the hub, these are :func:`beam_points` ``(theta_t - delta, theta_t)``.
    """
    points = beam_points(0.0, delta, length_m=length_m, n_points=n_points)
    c, sn = np.cos(delta), np.sin(delta)
    chord = np.column_stack((c * points[:, 0] + sn * points[:, 1], -sn * points[:, 0] + c * points[:, 1]))
    chord[-1] = (length_m, 0.0)  # the rotation's rounding (~1e-17 m) off, so the end is one constant
    return chord


def polyline_segments(points_xy: npt.NDArray[np.float64], *, z_m: float) -> npt.NDArray[np.float32]:
    """Consecutive points as line segments at height ``z_m``: shape ``(n - 1, 2, 3)`` float32,
    the layout of viser's ``add_line_segments``."""
    xyz = np.column_stack((points_xy, np.full(len(points_xy), z_m)))
    return np.stack((xyz[:-1], xyz[1:]), axis=1).astype(np.float32)

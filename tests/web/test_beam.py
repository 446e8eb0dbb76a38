"""The bent-beam geometry: endpoints, clamped tangent, smoothness, exaggeration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from web.beam import (
    LINK_LENGTH_M,
    MAX_DRAWN_DEFLECTION_RAD,
    beam_points,
    cantilever_profile,
    chord_frame_points,
    drawn_angles,
    polyline_segments,
)

angles = st.floats(-math.pi, math.pi, allow_nan=False)
deflections = st.floats(-MAX_DRAWN_DEFLECTION_RAD, MAX_DRAWN_DEFLECTION_RAD, allow_nan=False)
N = 65
H = 1.0 / (N - 1)  # normalised point spacing


def test_profile_is_the_static_cantilever_shape() -> None:
    s = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(cantilever_profile(s), (3 * s**2 - s**3) / 2, rtol=0, atol=1e-15)
    assert cantilever_profile(0.0) == 0.0 and cantilever_profile(1.0) == 1.0


@given(theta_m=angles, delta=deflections)
def test_passes_through_hub_and_tip(theta_m: float, delta: float) -> None:
    theta_t = theta_m + delta
    p = beam_points(theta_m, theta_t, n_points=N)
    # Tolerance: a few ulps of 0.5 m; the endpoints are computed in closed form.
    np.testing.assert_allclose(p[0], (0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(p[-1], LINK_LENGTH_M * np.array([math.cos(theta_t), math.sin(theta_t)]), atol=1e-12)


@given(theta_m=angles, delta=deflections)
def test_clamped_at_hub_and_smooth(theta_m: float, delta: float) -> None:
    p = beam_points(theta_m, theta_m + delta, n_points=N)
    seg = np.diff(p, axis=0)
    heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    # Clamped end: the first chord leaves along theta_m up to the profile's h^2 term,
    # slope of chord 0 = tan(delta) * phi(h)/h = tan(delta) * 1.5 h (to first order).
    first_error = abs(math.remainder(heading[0] - theta_m, 2 * math.pi))
    assert first_error <= 1.5 * H * abs(math.tan(delta)) + 1e-12
    # Smooth: the turn between chords is bounded by the curvature, phi'' <= 3, times the
    # spacing: |tan delta| * 3 h per chord (plus slack for the cos(delta) chord scaling).
    turns = np.diff(heading)
    assert np.max(np.abs(turns)) <= 3.0 * H * abs(math.tan(delta)) * 1.05 + 1e-12
    # It bends one way only: a tip load gives a curvature of one sign (no kinks, no S).
    assert np.all(turns * np.sign(delta) >= -1e-12)


def test_undeflected_beam_is_straight() -> None:
    p = beam_points(0.3, 0.3, n_points=N)
    np.testing.assert_allclose(np.arctan2(p[1:, 1], p[1:, 0]), 0.3, atol=1e-12)


def test_drawn_angles_magnify_the_bend_and_keep_the_tip_where_it_is() -> None:
    """The disc used to be drawn at theta_m + k (theta_t - theta_m): at the default k = 5 the angle
    ring under it read 0.6 rad for a tip at 0.52. Now the tip and the reference are drawn at their
    true angles and the hub is turned back by the magnified deflection."""
    assert drawn_angles(0.5, 0.52, 0.51) == pytest.approx((0.5, 0.52, 0.51), abs=1e-15)
    hub, tip, ref = drawn_angles(0.5, 0.52, 0.51, exaggeration=10.0)
    assert (tip, ref) == (0.52, 0.51) and hub == pytest.approx(0.52 - 10.0 * 0.02, abs=1e-12)
    hub, tip, _ = drawn_angles(0.0, 0.5, 0.0, exaggeration=20.0)
    assert tip == 0.5 and tip - hub == pytest.approx(MAX_DRAWN_DEFLECTION_RAD)


def test_segments_layout_for_viser() -> None:
    segs = polyline_segments(beam_points(0.0, 0.1, n_points=5), z_m=0.01)
    assert segs.shape == (4, 2, 3) and segs.dtype == np.float32
    np.testing.assert_array_equal(segs[1:, 0], segs[:-1, 1])  # consecutive: a connected polyline
    assert np.all(segs[..., 2] == np.float32(0.01))


@given(theta_t=angles, delta=deflections)
def test_chord_frame_ends_at_L_and_turns_into_the_beam(theta_t: float, delta: float) -> None:
    """The scene hangs the disc at (L, 0) of the chord frame: the beam must end exactly there for
    every deflection, and turned by theta_t be the beam from hub angle theta_t - delta."""
    chord = chord_frame_points(delta, n_points=N)
    assert tuple(chord[-1]) == (LINK_LENGTH_M, 0.0)  # exact: one constant, whatever update is drawn
    c, s = math.cos(theta_t), math.sin(theta_t)
    turned = np.column_stack((c * chord[:, 0] - s * chord[:, 1], s * chord[:, 0] + c * chord[:, 1]))
    # a rotation and back in float64: ~1e-16 m per coordinate on a 0.5 m beam
    np.testing.assert_allclose(turned, beam_points(theta_t - delta, theta_t, n_points=N), rtol=0, atol=1e-12)

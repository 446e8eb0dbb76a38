"""Issue 11, finding 6: the reference ghost and the tip disc never share a face at rest (they
z-fought into radial stripes), and the ghost still follows the reference."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
import viser

from web.beam import LINK_LENGTH_M
from web.scene import DISC_HEIGHT_M, RigScene


@pytest.fixture
def scene() -> Iterator[RigScene]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield RigScene(server)
    server.stop()


def _z_span(centre_z: float, height: float) -> tuple[float, float]:
    return centre_z - height / 2.0, centre_z + height / 2.0


def test_ghost_and_disc_share_no_face_at_rest(scene: RigScene) -> None:
    scene.update(0.7, 0.7, 0.7)  # at rest: tip on its reference
    tip_low, tip_high = _z_span(scene.tip.position[2], scene.tip.height)
    ghost_low, ghost_high = _z_span(scene.ghost.position[2], scene.ghost.height)
    # no coplanar caps, and the ghost's top cap inside the disc (hidden but for the ring)
    assert min(abs(a - b) for a in (tip_low, tip_high) for b in (ghost_low, ghost_high)) > DISC_HEIGHT_M / 10
    assert tip_low < ghost_high < tip_high
    assert scene.ghost.radius > scene.tip.radius * 1.05  # side walls apart: the ring is visible
    assert scene.ghost.position[:2] == pytest.approx(scene.disc_centre()[:2])


def test_ghost_follows_the_reference(scene: RigScene) -> None:
    scene.update(0.0, 0.0, 0.5, exaggeration=1.0)
    x, y, _ = scene.ghost.position
    assert math.atan2(y, x) == pytest.approx(0.5)


def test_the_rig_scene_asks_for_no_environment_map_and_no_shadows() -> None:
    """A browser without a GPU (SwiftShader) spent its first ~30 s compiling viser's default
    environment map (a gain-map HDRI filtered to a PMREM cube) and drew a running dashboard at
    2-3 frames/s with it and the default lights' shadow pass; without both, ~5 s and 5-8 frames/s
    (bench/bench_dashboard.py "page warm-up"). The scene's own lights stay on."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        sent: list[object] = []
        interface = server.scene._websock_interface
        queue = interface.queue_message
        interface.queue_message = lambda message: (sent.append(message), queue(message))[1]  # type: ignore[method-assign]
        RigScene(server)
        by_type = {type(m).__name__: m for m in sent}
        assert by_type["EnvironmentMapMessage"].hdri_data is None  # type: ignore[attr-defined]
        lights = by_type["EnableLightsMessage"]
        assert lights.enabled and not lights.cast_shadow  # type: ignore[attr-defined]
    finally:
        server.stop()


def test_the_disc_and_the_ghost_are_drawn_where_the_ring_reads_the_tip(scene: RigScene) -> None:
    """At the default deflection × 5 the disc stood at theta_m + 5 (theta_t - theta_m): a tip at
    0.25 rad sat on the ring's 0.45 rad. Now the disc and the ghost are at the true angles, at
    radius L, and the beam (magnified bend) still ends on the disc and leaves the hub clamped."""
    theta_m, theta_t, theta_ref = 0.21, 0.25, 0.3
    scene.update(theta_m, theta_t, theta_ref, exaggeration=5.0)
    x, y, _ = scene.disc_centre()
    # float32 on the wire and a quaternion's half-angle: ~1e-7 rad, far below a pixel (1 mrad at 0.5 m)
    assert math.atan2(y, x) == pytest.approx(theta_t, abs=1e-6)
    assert math.hypot(x, y) == pytest.approx(LINK_LENGTH_M, abs=1e-9)
    gx, gy, _ = scene.ghost.position
    assert math.atan2(gy, gx) == pytest.approx(theta_ref, abs=1e-6)
    # the beam in the arm's frame ends at the disc; its first segment points along the drawn hub
    segments = np.asarray(scene.beam.points)
    assert tuple(segments[-1, 1, :2]) == pytest.approx((LINK_LENGTH_M, 0.0), abs=1e-6)
    w, _x, _y, z = scene.hub.wxyz
    hub_angle = 2.0 * math.atan2(z, w)
    first = segments[0, 1, :2] - segments[0, 0, :2]
    # the first of 32 segments turns by ~1/32 of the bend's hub slope: within 0.05 rad of the hub
    assert math.atan2(first[1], first[0]) + theta_t == pytest.approx(hub_angle, abs=0.05)
    assert hub_angle == pytest.approx(theta_t - 5.0 * (theta_t - theta_m), abs=1e-6)


def test_the_replay_label_is_outside_the_discs_reach() -> None:
    """The 3D REPLAY label stood 0.12 m above the hub, over the beam in the page's view. It is
    now outside the circle the tip disc sweeps, anchored to grow away from it."""
    from web.beam import TIP_DISC_DIAMETER_M
    from web.records_panel import REPLAY_LABEL_POSITION_M

    x, y, _z = REPLAY_LABEL_POSITION_M
    assert math.hypot(x, y) > LINK_LENGTH_M + TIP_DISC_DIAMETER_M / 2
    assert x < 0 < y  # up-left of the hub, with a bottom-right anchor: the label extends away from the rig

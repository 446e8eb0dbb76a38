"""The rig in 3D at true scale: base, motor hub, bent beam, tip disc and reference ghost.

z is up; the beam turns in the plane z = 0 about the motor's vertical axis (Fig. 1, 3).
Lengths are the rig's (Sec. IV-A): L = 0.5 m beam of 3 mm diameter, 90 mm tip disc.
Only the beam, the hub angle and the two discs change per frame; :meth:`RigScene.update`
sends them inside one ``atomic()`` block.

That alone does not keep the beam on its disc. viser's client applies a node's pose (position,
orientation) on its next animation frame but a line's points on React's next commit, which a
busy page puts off for many frames (the README sequence showed the disc a whole move away from
the beam's end: client/src/MessageHandler.tsx, ``SetPositionMessage`` vs
``SceneNodeUpdateMessage``). So the beam and the disc hang from one frame, ``/rig/arm``, turned
to the tip's angle by a pose: the beam is drawn in that chord frame, where its end is
``(L, 0, 0)`` whatever the deflection, and the disc sits there for good. Whichever of its
points a browser is still drawing, the beam ends on the disc.
"""

from __future__ import annotations

import math

import numpy as np
import viser

from web.beam import (
    LINK_LENGTH_M,
    TIP_DISC_DIAMETER_M,
    chord_frame_points,
    drawn_angles,
    polyline_segments,
)

BEAM_DIAMETER_M = 0.003  # carbon-fibre rod, Sec. IV-A
BEAM_SEGMENTS = 32
DISC_HEIGHT_M = 0.012
HUB_RADIUS_M = 0.018
GHOST_RADIUS_SCALE = 1.15
GHOST_HEIGHT_M = DISC_HEIGHT_M / 2.0
GHOST_Z_M = -DISC_HEIGHT_M / 2.0  # spans [-3H/4, -H/4]: its top face is inside the disc
_BEAM_COLOUR = (40, 40, 40)


def yaw_wxyz(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``theta`` rad about +z."""
    return (math.cos(theta / 2.0), 0.0, 0.0, math.sin(theta / 2.0))


def _ring_segments(radius_m: float, *, n: int = 96, z_m: float = 0.0) -> np.ndarray:
    phi = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return polyline_segments(np.column_stack((radius_m * np.cos(phi), radius_m * np.sin(phi))), z_m=z_m)


def _tick_segments(radius_m: float, *, step_deg: float = 15.0, z_m: float = 0.0) -> np.ndarray:
    segs = []
    for deg in np.arange(0.0, 360.0, step_deg):
        phi = math.radians(deg)
        inner = radius_m - (0.03 if deg % 90 == 0 else 0.015)
        d = np.array([math.cos(phi), math.sin(phi), 0.0])
        segs.append([inner * d + [0, 0, z_m], radius_m * d + [0, 0, z_m]])
    return np.asarray(segs, dtype=np.float32)


CAMERA_FOV_RAD = math.radians(50.0)  # vertical field of view
#: The view's direction: from the front (-y), 39 degrees down, the paper's 0 -> 1 rad sweep in front.
VIEW_DIRECTION = np.array([-0.02, 0.88, -0.71]) / np.linalg.norm([-0.02, 0.88, -0.71])
#: Radius that holds the whole rig, any angle (m): the beam, the tip disc and the 0/90/180/270 labels.
FIT_RADIUS_M = LINK_LENGTH_M + 0.09
FIT_MARGIN = 0.04  # of the usable height/width, left free on every side


def set_initial_camera(server: viser.ViserServer) -> None:
    """Look at the half of the table the paper's moves (0 -> 1 rad) sweep (before a browser's
    canvas size is known; :func:`fit_camera` then frames the whole rig in it)."""
    server.initial_camera.position = (0.22, -0.68, 0.68)
    server.initial_camera.look_at = (0.2, 0.2, -0.03)
    server.initial_camera.fov = CAMERA_FOV_RAD


def rig_outline(*, radius_m: float = FIT_RADIUS_M, n: int = 72) -> np.ndarray:
    """Points (n * 2 + 1, 3) in m that the view must hold: a circle round the rig at beam height
    and at the table, and the foot of the base."""
    phi = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ring = np.column_stack((radius_m * np.cos(phi), radius_m * np.sin(phi)))
    return np.vstack((np.column_stack((ring, np.full(n, DISC_HEIGHT_M))),
                      np.column_stack((ring, np.full(n, -0.03))), [[0.0, 0.0, -0.105]]))


def project(points: np.ndarray, position: np.ndarray, look_at: np.ndarray, *, width_px: float,
            height_px: float, fov_rad: float = CAMERA_FOV_RAD) -> np.ndarray:
    """Pixel coordinates (n, 2), x right and y down from the canvas' top-left, of world ``points``
    (n, 3) seen by a z-up pinhole camera at ``position`` looking at ``look_at`` (three.js'
    PerspectiveCamera with vertical field of view ``fov_rad``)."""
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    q = points - position
    depth = q @ forward
    focal = (height_px / 2.0) / math.tan(fov_rad / 2.0)
    return np.column_stack((width_px / 2.0 + focal * (q @ right) / depth,
                            height_px / 2.0 - focal * (q @ up) / depth))


def fit_camera(width_px: float, height_px: float, *, bottom_px: float = 0.0,
               fov_rad: float = CAMERA_FOV_RAD) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) in m of the camera that shows all of :func:`rig_outline` in a canvas of
    ``width_px`` x ``height_px`` whose lowest ``bottom_px`` are covered (the e-stop panel floats
    there), as large as the margins allow.

    The direction stays :data:`VIEW_DIRECTION`; the rig's centre is put on the ray through the
    middle of the free part of the canvas, and the distance is the smallest at which every
    outline point lands inside it (bisection: the projected outline shrinks as the camera backs off).
    """
    usable = max(height_px - bottom_px, 0.25 * height_px)
    mx, my = FIT_MARGIN * width_px, FIT_MARGIN * usable
    focal = (height_px / 2.0) / math.tan(fov_rad / 2.0)
    forward = VIEW_DIRECTION
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    ray = forward - ((usable / 2.0 - height_px / 2.0) / focal) * up  # through the free part's middle
    outline = rig_outline()

    def fits(k: float) -> bool:
        position = -k * ray
        px = project(outline, position, position + forward, width_px=width_px, height_px=height_px,
                     fov_rad=fov_rad)
        return bool((px[:, 0] >= mx).all() and (px[:, 0] <= width_px - mx).all()
                    and (px[:, 1] >= my).all() and (px[:, 1] <= usable - my).all())

    near, far = 0.3, 30.0
    for _ in range(40):  # to 30 m / 2^40: far below a pixel
        mid = 0.5 * (near + far)
        near, far = (near, mid) if fits(mid) else (mid, far)
    position = -far * ray
    return position, position + far * float(ray @ forward) * forward  # orbit about the rig's depth


class RigScene:
    """Scene objects of one rig under ``/rig``; ``exaggeration`` magnifies the drawn deflection
    (the beam's bend; the tip disc and the reference stay at their true angles on the ring).

    ``target`` is the server (every browser sees one scene) or one browser's
    :class:`viser.ClientHandle` (that browser's own scene: the dashboard draws each browser
    at its own exaggeration)."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, *, length_m: float = LINK_LENGTH_M) -> None:
        self.length_m = length_m
        scene = target.scene
        self._target = target
        scene.set_up_direction("+z")
        # no environment map and no shadow pass: a browser without a GPU (SwiftShader) spent its
        # first 28 s filtering viser's default HDRI and compiling for it, and drew a running page
        # at 2.5 frames/s with both (5 s and 5-8 frames/s without; bench/bench_dashboard.py)
        scene.configure_environment_map(None)
        scene.configure_default_lights(True, cast_shadow=False)
        if isinstance(target, viser.ViserServer):
            set_initial_camera(target)
        scene.add_grid("/rig/table", width=1.6, height=1.6, cell_size=0.1, position=(0.0, 0.0, -0.03))
        scene.add_line_segments(
            "/rig/protractor", _ring_segments(length_m, z_m=-0.025), (170, 170, 170), thickness=0.002
        )
        scene.add_line_segments(
            "/rig/ticks", _tick_segments(length_m, z_m=-0.025), (150, 150, 150), thickness=0.002
        )
        for deg in (0, 90, 180, 270):
            phi = math.radians(deg)
            r = length_m + 0.05
            scene.add_label(f"/rig/label_{deg}", f"{deg}°", position=(r * math.cos(phi), r * math.sin(phi), -0.025),
                            anchor="center-center")
        scene.add_cylinder("/rig/base", radius=0.032, height=0.09, color=(70, 76, 84), position=(0.0, 0.0, -0.06))
        self.hub = scene.add_frame("/rig/hub", show_axes=False)
        scene.add_cylinder("/rig/hub/shaft", radius=HUB_RADIUS_M, height=0.03, color=(150, 156, 164))
        scene.add_box("/rig/hub/pointer", color=(230, 120, 30), dimensions=(0.03, 0.006, 0.031),
                      position=(0.012, 0.0, 0.0))
        # the beam and the disc: children of one frame turned to the tip's angle (module docstring)
        self.arm = scene.add_frame("/rig/arm", show_axes=False)
        self.beam = scene.add_line_segments(
            "/rig/arm/beam", self._segments(0.0), _BEAM_COLOUR, thickness=BEAM_DIAMETER_M
        )
        radius = TIP_DISC_DIAMETER_M / 2.0
        # the reference ghost is wider and thinner than the disc, its top face inside the disc:
        # at rest it shows as a blue ring round the disc, no two faces share a plane (no z-fight)
        self.ghost = scene.add_cylinder(
            "/rig/reference_tip", radius=GHOST_RADIUS_SCALE * radius, height=GHOST_HEIGHT_M, color=(90, 160, 255),
            opacity=0.35, position=(length_m, 0.0, GHOST_Z_M), cast_shadow=False,
        )
        self.tip = scene.add_cylinder(
            "/rig/arm/tip", radius=radius, height=DISC_HEIGHT_M, color=(225, 95, 40), position=(length_m, 0.0, 0.0)
        )
        self.updates_sent = 0

    def _segments(self, delta: float) -> np.ndarray:
        points = chord_frame_points(delta, length_m=self.length_m, n_points=BEAM_SEGMENTS + 1)
        return polyline_segments(points, z_m=0.0)

    def update(self, theta_m: float, theta_t: float, theta_t_ref: float, *, exaggeration: float = 1.0) -> None:
        """Move the rig to hub angle ``theta_m``, tip ``theta_t`` and reference ``theta_t_ref`` (rad)."""
        # the disc and the ghost where the angle ring says; the magnified bend goes into the hub
        hub_angle, tip_angle, ref_angle = drawn_angles(theta_m, theta_t, theta_t_ref, exaggeration=exaggeration)
        L = self.length_m
        with self._target.atomic():
            self.hub.wxyz = yaw_wxyz(hub_angle)
            self.arm.wxyz = yaw_wxyz(tip_angle)
            self.beam.points = self._segments(tip_angle - hub_angle)
            self.ghost.position = (L * math.cos(ref_angle), L * math.sin(ref_angle), GHOST_Z_M)
        self.updates_sent += 1

    def disc_centre(self) -> tuple[float, float, float]:
        """Where the tip disc's centre was last sent, in the rig's frame (m): its fixed place in
        ``/rig/arm`` turned by that frame's angle."""
        w, _x, _y, z = self.arm.wxyz
        angle = 2.0 * math.atan2(z, w)
        x, y, height = self.tip.position
        return (x * math.cos(angle) - y * math.sin(angle), x * math.sin(angle) + y * math.cos(angle), height)

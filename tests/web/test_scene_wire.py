"""Issue 11, finding 1, on the wire: the beam ends on the tip disc in every frame a browser can
draw, even a browser that is still drawing an older update's beam.

viser's client applies a node's pose (``SetPositionMessage``, ``SetOrientationMessage``) on its
next animation frame but a line's points (``SceneNodeUpdateMessage``) on React's next commit
(client/src/MessageHandler.tsx), which a busy page puts off for many frames: the README's
image sequence showed the disc a whole move away from the beam's end. This test replays the
scene's messages through that rule, poses at once and points ``lag`` updates late, and walks
the node names' parents as the client does.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import viser

from web.beam import LINK_LENGTH_M, beam_points, drawn_angles
from web.scene import RigScene

#: viser sends the points as float32: ~3e-8 m of rounding on a 0.5 m beam. 1 mm is 1/90 of the
#: disc's diameter; a beam drawn one 500 Hz update late is off by the tip's travel in 2 ms.
COINCIDE_M = 1e-3


class ClientModel:
    """The scene as a browser holds it: poses as sent, each line's points ``lag`` updates old."""

    def __init__(self, lag: int) -> None:
        self.lag = lag
        self.position: dict[str, np.ndarray] = {}
        self.wxyz: dict[str, np.ndarray] = {}
        self.points: dict[str, list[np.ndarray]] = {}

    def receive(self, message: Any) -> None:
        kind, name = type(message).__name__, getattr(message, "name", None)
        if name is None:
            return
        if kind == "SetPositionMessage":
            self.position[name] = np.asarray(message.position, dtype=float)
        elif kind == "SetOrientationMessage":
            self.wxyz[name] = np.asarray(message.wxyz, dtype=float)
        elif kind == "SceneNodeUpdateMessage" and "points" in message.updates:
            self.points[name].append(np.asarray(message.updates["points"], dtype=float))
        elif kind.endswith("Message") and hasattr(getattr(message, "props", None), "points"):
            self.points[name] = [np.asarray(message.props.points, dtype=float)]  # the node is added

    def drawn_points(self, name: str) -> np.ndarray:
        history = self.points[name]
        return history[max(0, len(history) - 1 - self.lag)]

    def to_world(self, name: str, point: np.ndarray) -> np.ndarray:
        """``point`` in node ``name``'s frame, in the world: through every parent in the name."""
        parts = name.strip("/").split("/")
        for k in range(len(parts), 0, -1):
            node = "/" + "/".join(parts[:k])
            w, x, y, z = self.wxyz.get(node, np.array([1.0, 0.0, 0.0, 0.0]))
            rotation = np.array([
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ])
            point = rotation @ point + self.position.get(node, np.zeros(3))
        return point


@pytest.fixture
def wired() -> Iterator[tuple[RigScene, list[Any]]]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    sent: list[Any] = []
    interface = server.scene._websock_interface
    queue = interface.queue_message

    def record(message: Any) -> None:
        sent.append(message)
        queue(message)

    interface.queue_message = record  # type: ignore[method-assign]
    try:
        yield RigScene(server), sent
    finally:
        server.stop()


def _a_move(n: int = 120) -> Iterator[tuple[float, float, float]]:
    """(theta_m, theta_t, theta_t_ref) through a 0 -> 1 rad move whose tip lags and overshoots."""
    for t in np.linspace(0.0, 1.0, n):
        ref = 0.5 * (1 - math.cos(math.pi * t))
        theta_t = ref - 0.15 * math.sin(2 * math.pi * t)
        yield theta_t + 0.2 * math.sin(3 * math.pi * t), theta_t, ref


@pytest.mark.parametrize("lag", [0, 1, 5, 60])
def test_the_beam_ends_on_the_disc_whichever_update_of_its_points_is_drawn(
    wired: tuple[RigScene, list[Any]], lag: int,
) -> None:
    scene, sent = wired
    client = ClientModel(lag)
    seen = 0
    gaps = []
    for theta_m, theta_t, ref in _a_move():
        scene.update(theta_m, theta_t, ref, exaggeration=3.0)
        for message in sent[seen:]:
            client.receive(message)
        seen = len(sent)
        end = client.to_world(scene.beam.name, client.drawn_points(scene.beam.name)[-1, 1])
        centre = client.to_world(scene.tip.name, np.zeros(3))
        gaps.append(float(np.linalg.norm(end - centre)))
    assert max(gaps) < COINCIDE_M, f"beam end {max(gaps) * 1e3:.1f} mm from the disc"


def test_the_up_to_date_picture_is_the_bent_beam_at_the_drawn_angles(wired: tuple[RigScene, list[Any]]) -> None:
    """With nothing late, the browser draws beam_points (the cantilever, hub to tip) and the disc
    at radius L on the drawn tip angle: the frame change moved nothing on screen."""
    scene, sent = wired
    client = ClientModel(lag=0)
    for theta_m, theta_t, ref in _a_move(30):
        scene.update(theta_m, theta_t, ref, exaggeration=3.0)
    for message in sent:
        client.receive(message)
    theta_m, theta_t, ref = list(_a_move(30))[-1]
    hub_angle, tip_angle, _ = drawn_angles(theta_m, theta_t, ref, exaggeration=3.0)
    assert tip_angle == theta_t  # the disc where the ring reads the tip
    segments = client.drawn_points(scene.beam.name)
    drawn = np.array([client.to_world(scene.beam.name, p) for p in [*segments[:, 0], segments[-1, 1]]])
    expected = beam_points(hub_angle, tip_angle, n_points=len(drawn))
    # float32 points turned by a float32-rounded quaternion: ~1e-7 m; 1e-6 m is far below a pixel
    np.testing.assert_allclose(drawn[:, :2], expected, atol=1e-6)
    centre = client.to_world(scene.tip.name, np.zeros(3))
    np.testing.assert_allclose(centre[:2], LINK_LENGTH_M * np.array([math.cos(tip_angle), math.sin(tip_angle)]),
                               atol=1e-6)
    assert scene.disc_centre()[:2] == pytest.approx(tuple(centre[:2]), abs=1e-9)

"""The layout mechanisms without a page (wire clients, tests/web/test_display.py): a browser's
camera is framed on the whole rig for the canvas size it reports, again when that size changes;
the projector view is that browser's only."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from tests.web.test_display import WireClient
from web.browser import wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.display import PROJECTOR_OMEGA0_HEIGHT_PX, SAFETY_BOTTOM_PX, ClientView
from web.fake_source import FakeSource
from web.plots import PLOT_HEIGHT_PX
from web.scene import fit_camera, project, rig_outline


@pytest.fixture
def dashboard() -> Iterator[DashboardHandle]:
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield handle
    handle.stop()
    source.close()


def _views(handle: DashboardHandle, n: int) -> list[ClientView]:
    wait_for(lambda: len(handle._dashboard.views()) >= n, timeout_s=30, what=f"{n} views")
    return handle._dashboard.views()


def _camera_message(width: int, height: int) -> dict[str, object]:
    return {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 1.0],
            "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": height, "image_width": width,
            "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0]}


def test_the_camera_is_framed_for_the_canvas_and_refit_when_it_changes(dashboard: DashboardHandle) -> None:
    client = WireClient(dashboard.port)  # reports an 800 x 600 canvas
    try:
        (view,) = _views(dashboard, 1)
        wait_for(lambda: view.framed_for == (800, 600), timeout_s=30, what="the first framing")
        position, look_at = fit_camera(800, 600, bottom_px=SAFETY_BOTTOM_PX)
        camera = view.client.camera
        wait_for(lambda: np.allclose(camera.position, position) and np.allclose(camera.look_at, look_at),
                 timeout_s=30, what="the framed camera")
        client.send(_camera_message(478, 768))  # 1366 x 768 between the docked panels
        wait_for(lambda: view.framed_for == (478, 768), timeout_s=30, what="the refit")
        position, look_at = fit_camera(478, 768, bottom_px=SAFETY_BOTTOM_PX)
        wait_for(lambda: np.allclose(view.client.camera.position, position), timeout_s=30, what="the new camera")
    finally:
        client.close()


@pytest.mark.parametrize(("width", "height"), [(478, 768), (1036, 1080), (322, 768)])
def test_fit_camera_holds_the_rig_in_the_free_part(width: int, height: int) -> None:
    position, look_at = fit_camera(width, height, bottom_px=SAFETY_BOTTOM_PX)
    px = project(rig_outline(), position, look_at, width_px=width, height_px=height)
    assert (px[:, 0] >= 0).all() and (px[:, 0] <= width).all()
    assert (px[:, 1] >= 0).all() and (px[:, 1] <= height - SAFETY_BOTTOM_PX).all()  # above the e-stop panel
    # as large as it fits: the outline touches the margin on one axis (4 % of the span, +1 px of bisection)
    span_x, span_y = np.ptp(px[:, 0]) / width, np.ptp(px[:, 1]) / (height - SAFETY_BOTTOM_PX)
    assert max(span_x, span_y) > 0.9


def test_the_projector_view_is_that_browsers_only(dashboard: DashboardHandle) -> None:
    first, second = WireClient(dashboard.port), WireClient(dashboard.port)
    try:
        wait_for(lambda: len(dashboard._dashboard.views()) >= 2, timeout_s=30, what="two views")
        ids = sorted(dashboard._dashboard._views)  # viser numbers clients in connection order
        a, b = (dashboard._dashboard.view_of(i) for i in ids)
        # the page's checkbox sends a GuiUpdateMessage with that browser's own handle's uuid
        uuid = a.projector_box._impl.uuid
        first.set_gui(uuid, True)
        wait_for(lambda: a.projector, timeout_s=30, what="the projector view")
        assert a.plots.omega0.height == PROJECTOR_OMEGA0_HEIGHT_PX and "font-size" in a.projector_css.content
        assert not b.projector and b.plots.omega0.height == PLOT_HEIGHT_PX and b.projector_css.content == ""
        first.set_gui(uuid, False)
        wait_for(lambda: not a.projector, timeout_s=30, what="back to the normal view")
        assert a.plots.omega0.height == PLOT_HEIGHT_PX
    finally:
        first.close()
        second.close()

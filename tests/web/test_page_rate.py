"""The page's cost: numbers that change at every sample (the status line's run time, the plots'
readout) are re-sent at most at TEXT_EVERY's rate, not every frame: each update re-renders a
whole HTML block in every browser (30 a second each, with the plots and the 3D view, kept a
2-core machine's browser busy while the loop shared its cores)."""

from __future__ import annotations

from typing import Any

from tests.web.test_display import WireClient
from web.browser import wait_for
from web.dashboard import FRAME_RATE_HZ, TEXT_EVERY, start_dashboard
from web.fake_source import FakeSource


def _count_sends(handle: Any, into: dict[str, int], name: str) -> None:
    """Count what ``handle`` (a viser GUI handle) sends of its ``content``."""
    queue = handle._queue_update

    def counted(prop: str, value: Any) -> None:
        if prop == "content":
            into[name] = into.get(name, 0) + 1
        queue(prop, value)

    handle._queue_update = counted


def test_the_status_and_the_readout_are_sent_at_the_text_rate_while_a_run_goes() -> None:
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    viewer = WireClient(handle.port)
    try:
        wait_for(lambda: handle._dashboard.views(), timeout_s=30, what="the browser's view")
        source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime",
                     "params": {"run": {"duration": 30.0}}})
        wait_for(lambda: source.snapshot()["phase"] == "running" and source.snapshot()["t"] > 0.2,
                 timeout_s=30, what="the run going")
        sent: dict[str, int] = {}
        _count_sends(handle._dashboard.panel._status, sent, "status")
        _count_sends(handle._dashboard.views()[0].plots.readout, sent, "readout")
        first = handle.stats.frames
        n = int(2 * FRAME_RATE_HZ)
        wait_for(lambda: handle.stats.frames >= first + n, timeout_s=60, what=f"{n} frames")
        frames = handle.stats.frames - first
        assert source.snapshot()["phase"] == "running"  # one phase: no extra text frame
        # the run time moves at every frame, so every text frame sends; +1: both ends of the interval
        for name in ("status", "readout"):
            assert 0 < sent.get(name, 0) <= frames / TEXT_EVERY + 1, (name, sent, frames)
    finally:
        viewer.close()
        handle.stop()
        source.close()

"""Scroll-back per browser (web/scroll.py): the window end follows the run at the slider's
right end, stays where it is put otherwise, and "Live" (or a new run) follows again."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
import viser

from web.scroll import ScrollBack


@pytest.fixture
def scroll() -> Iterator[ScrollBack]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield ScrollBack.build(server.gui)
    server.stop()


def moved(scroll: ScrollBack, value: float) -> None:
    """What a browser's drag does: the slider's value changes without the frame thread."""
    scroll.end_slider.value = value


def test_live_follows_the_run_and_a_drag_anchors_the_window(scroll: ScrollBack) -> None:
    assert scroll.end(run_id="r1", t_end=12.3, window_s=10.0) is None
    assert scroll.end_slider.max == 13.0 and scroll.end_slider.value == 13.0
    assert scroll.end_slider.min == 0.0 and not scroll.end_slider.disabled
    moved(scroll, 11.0)
    assert scroll.end(run_id="r1", t_end=12.5, window_s=10.0) == 11.0
    assert scroll.end(run_id="r1", t_end=20.5, window_s=10.0) == 11.0  # the run goes on, the view stays
    assert scroll.end_slider.max == 21.0 and scroll.end_slider.value == 11.0
    assert scroll.end(run_id="r1", t_end=20.5, window_s=5.0) == 11.0
    moved(scroll, 21.0)  # dragged back to the right end: live
    assert scroll.end(run_id="r1", t_end=20.6, window_s=10.0) is None
    moved(scroll, 2.0)  # before the first window's end: the first window
    assert scroll.end(run_id="r1", t_end=20.7, window_s=10.0) == 10.0 and scroll.end_slider.value == 10.0
    scroll.go_live = True  # the "Live" button
    assert scroll.end(run_id="r1", t_end=20.8, window_s=10.0) is None and scroll.end_slider.value == 21.0


def test_a_new_run_starts_live(scroll: ScrollBack) -> None:
    scroll.end(run_id="r1", t_end=30.0, window_s=10.0)
    moved(scroll, 14.0)
    assert scroll.end(run_id="r1", t_end=30.0, window_s=10.0) == 14.0
    assert scroll.end(run_id="r2", t_end=0.5, window_s=10.0) is None
    # 0 to one window (not the window's end to one step more: "10 - 10.1"), and nothing to scroll to yet
    assert scroll.end_slider.min == 0.0 and scroll.end_slider.max == 10.0 and scroll.end_slider.value == 10.0
    assert scroll.end_slider.disabled
    assert scroll.end(run_id="r2", t_end=10.5, window_s=10.0) is None and not scroll.end_slider.disabled


@pytest.mark.parametrize("forged", [math.nan, 1e308, -5.0, "x"])
def test_a_forged_value_is_replaced_in_the_page(scroll: ScrollBack, forged: object) -> None:
    scroll.end(run_id="r1", t_end=30.0, window_s=10.0)
    moved(scroll, 17.0)
    assert scroll.end(run_id="r1", t_end=30.0, window_s=10.0) == 17.0
    scroll.end_slider._impl.value = forged  # type: ignore[assignment]  (what a forged message sets)
    end = scroll.end(run_id="r1", t_end=30.0, window_s=10.0)
    value = scroll.end_slider.value
    assert isinstance(value, float) and 10.0 <= value <= 30.0
    assert end is None or 10.0 <= end <= 30.0
    assert value == (30.0 if end is None else end)  # the page shows what is used

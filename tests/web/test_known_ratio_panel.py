"""Issue 13: the controller panel shows the shown run's ratio to a loop that knew omega0,
labelled simulation only; on hardware (no figure in the snapshot) it shows no line at all."""

from __future__ import annotations

from tests.web.test_panel import snapshot
from web.panel import controller_html
from web.source import KnownRatio


def _known(**overrides: object) -> KnownRatio:
    known: KnownRatio = {"status": "done", "first_move": 123.4, "payload_move": None, "unavailable": None}
    known.update(overrides)  # type: ignore[typeddict-item]
    return known


def test_the_ratio_is_shown_labelled_simulation_only() -> None:
    text = controller_html(snapshot(known_omega0=_known()))
    assert 'data-testid="known-ratio"' in text and "simulation only" in text
    assert "×123" in text and "payload" not in text
    with_payload = controller_html(snapshot(known_omega0=_known(payload_move=48.25)))
    assert "×123" in with_payload and "after the payload change ×48.2" in with_payload


def test_the_figure_from_the_request_says_when_the_tip_arrived() -> None:
    late = _known(first_move=1.43, from_request={"ratio": 4930.3, "band_time_s": 2.33, "known_band_time_s": 0.83})
    text = controller_html(snapshot(known_omega0=late))
    assert "×1.43" in text and "from the request: ∫|error| ×4,930 that of the known loop" in text
    assert "within 1 % at 2.33 s (known loop at 0.83 s)" in text
    never = _known(from_request={"ratio": 180.6, "band_time_s": None, "known_band_time_s": 0.83})
    text = controller_html(snapshot(known_omega0=never))
    assert "×181" in text and "within 1 % not in the window" in text
    assert "from the request" not in controller_html(snapshot(known_omega0=_known()))  # an older record: none


def test_no_figure_is_not_drawn_as_zero() -> None:
    computing = controller_html(snapshot(known_omega0=_known(status="computing", first_move=None)))
    assert "computing" in computing and "×" not in computing.split('data-testid="known-ratio"')[1]
    off = controller_html(snapshot(known_omega0=_known(status="unavailable", first_move=None,
                                                       unavailable="run.known_shadow_max = 0 turns the replay off")))
    assert "known_shadow_max = 0" in off and "×0" not in off


def test_hardware_shows_no_line() -> None:
    assert "known-ratio" not in controller_html(snapshot())  # the key absent: a hardware source
    assert "known-ratio" not in controller_html(snapshot(known_omega0=None))

"""The banner's rules (web/safety.py), pure: FAULT with its reason, STALE when a running run's
data stops coming for longer than STALE_S, nothing otherwise; the page's own lines are there."""

from __future__ import annotations

from web.safety import PAGE_STALE_S, STALE_S, Freshness, banner_html

from .test_panel import snapshot


def test_fault_banner_names_its_reason() -> None:
    fresh = Freshness()
    assert fresh.banner(snapshot(phase="fault", fault_reason="watchdog: 3 missed periods"), last_seq=5,
                        now_s=0.0) == ("FAULT", "watchdog: 3 missed periods")


def test_stale_only_while_running_without_new_samples() -> None:
    fresh = Freshness()
    running = snapshot(phase="running")
    assert fresh.banner(running, last_seq=10, now_s=100.0) is None
    assert fresh.banner(running, last_seq=10, now_s=100.0 + 0.9 * STALE_S) is None
    kind, text = fresh.banner(running, last_seq=10, now_s=100.0 + 1.5 * STALE_S) or ("", "")
    assert kind == "STALE" and f"limit {STALE_S:g} s" in text
    assert fresh.banner(running, last_seq=11, now_s=100.0 + 1.6 * STALE_S) is None  # data again
    assert fresh.banner(snapshot(phase="stopped"), last_seq=11, now_s=200.0) is None  # a stopped run is not stale


def test_banner_html_holds_the_pages_own_lines() -> None:
    text = banner_html(("FAULT", "emergency <stop>"), beat=7)
    assert 'data-beat="7"' in text and "FAULT: emergency &lt;stop&gt;" in text
    assert 'data-testid="banner-disconnected"' in text and f"for {PAGE_STALE_S:g} s" in text
    assert 'data-testid="banner"' not in banner_html(None, beat=0)

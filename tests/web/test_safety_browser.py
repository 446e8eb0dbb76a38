"""Safety you can see, in headless Chromium: the e-stop by its keys (Esc, Space) while
idle and while running, the FAULT banner with its reason, 0 V in the readout, the e-stop
visible without scrolling, and the DISCONNECTED banner when the server process is killed."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.web.test_dashboard_browser import TIMEOUT_MS, open_dashboard
from web.browser import chromium, chromium_available, wait_for
from web.dashboard import start_dashboard
from web.fake_source import FakeSource
from web.safety import ESTOP_LABEL, KEYS_HELP

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
ROOT = Path(__file__).resolve().parents[2]


def _phase_is(page: Any, phase: str) -> None:
    page.wait_for_function(
        f"() => document.querySelector('[data-testid=phase]').innerText.includes('{phase}')", timeout=TIMEOUT_MS)


ESTOP_IN_VIEW_JS = f"""() => {{
  const button = [...document.querySelectorAll('button')].find(b => b.innerText.trim() === '{ESTOP_LABEL}');
  if (!button) return false;
  const r = button.getBoundingClientRect();
  return r.height > 0 && r.top >= 0 && r.bottom <= window.innerHeight && r.left >= 0 && r.right <= window.innerWidth;
}}"""


def _estop_in_view(page: Any) -> bool:
    return bool(page.evaluate(ESTOP_IN_VIEW_JS))


def test_estop_by_key_while_idle_and_while_running(shared_chromium: Any) -> None:
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(width=1366, height=768, browser=shared_chromium) as browsers:
            page = open_dashboard(browsers.new_context(), handle.port)
            _phase_is(page, "IDLE")
            assert _estop_in_view(page)
            # the status panel scrolled to its end: the e-stop does not move away
            page.mouse.move(150, 600)
            page.mouse.wheel(0, 3000)
            assert _estop_in_view(page)
            page.keyboard.press("Escape")  # idle: accepted, 0 V, latched fault
            _phase_is(page, "FAULT")
            banner = page.locator("[data-testid=banner]")
            banner.wait_for(timeout=TIMEOUT_MS)
            assert "FAULT: emergency stop" in banner.inner_text()
            source.send({"type": "reset"})
            _phase_is(page, "IDLE")
            page.locator("[data-testid=banner]").wait_for(state="detached", timeout=TIMEOUT_MS)
            source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime",
                         "params": {"run": {"duration": 30.0}}})
            _phase_is(page, "RUNNING")
            wait_for(lambda: abs(source.snapshot()["u"]) > 1e-3, timeout_s=30, what="the motor driven")
            page.keyboard.press("Escape")
            _phase_is(page, "FAULT")
            assert source.snapshot()["u"] == 0.0
            page.wait_for_function(
                "() => document.querySelector('[data-testid=readout]').innerText.includes('u +0.00 V')",
                timeout=TIMEOUT_MS)  # what the amplifier gets
            assert "FAULT: emergency stop" in page.locator("[data-testid=banner]").inner_text()
    finally:
        handle.stop()
        source.close()


FOCUS_TEXT_BOX_JS = """() => {
  const box = [...document.querySelectorAll('input')].find(i =>
    i.offsetParent && !i.disabled && !i.readOnly && (i.type === 'text' || i.type === 'number') &&
    !i.hasAttribute('aria-haspopup'));
  if (!box) return false;
  box.focus();
  return document.activeElement === box;
}"""
OPEN_DROPDOWN_JS = """() => {
  const select = [...document.querySelectorAll('input')].find(i =>
    i.offsetParent && !i.disabled && i.getAttribute('aria-haspopup') === 'listbox');
  if (!select) return false;
  select.focus();
  select.click();
  return document.activeElement === select;
}"""
DROPDOWN_OPEN_JS = """() => [...document.querySelectorAll('[role="listbox"]')].some(l => l.offsetParent !== null)"""
TEXT_BOX_FOCUSED_JS = """() => { const a = document.activeElement;
  return !!a && a.tagName === 'INPUT' && !a.readOnly && (a.type === 'text' || a.type === 'number') &&
    !a.hasAttribute('aria-haspopup'); }"""
FOCUS_START_JS = """() => {
  const b = [...document.querySelectorAll('button')].find(b => b.innerText.trim() === 'Start');
  if (!b || b.disabled) return false; b.focus(); return document.activeElement === b; }"""


class CountingSource(FakeSource):
    """A fake source that also lists the type of every command the page sent."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.sent: list[str] = []

    def send(self, command: Any) -> None:
        self.sent.append(command["type"])
        super().send(command)


def _fault_then_reset(page: Any, source: CountingSource) -> None:
    _phase_is(page, "FAULT")
    assert source.snapshot()["u"] == 0.0
    source.send({"type": "reset"})
    _phase_is(page, "IDLE")


def test_esc_that_closes_a_dropdown_or_leaves_a_text_box_does_not_stop_and_the_next_does(shared_chromium: Any) -> None:
    """Closing a dropdown with Esc used to fault the arm too (the key listener clicked the e-stop
    whatever had the focus). Now the Esc that closes a widget only closes it: the page's commands
    (in order, one websocket) show no e-stop before the second Esc's."""
    source = CountingSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(width=1366, height=768, browser=shared_chromium) as browsers:
            page = open_dashboard(browsers.new_context(), handle.port)
            _phase_is(page, "IDLE")
            assert KEYS_HELP in page.locator("[data-testid=keys-help]").inner_text()
            assert page.evaluate(OPEN_DROPDOWN_JS)
            page.wait_for_function(DROPDOWN_OPEN_JS, timeout=TIMEOUT_MS)
            page.keyboard.press("Escape")  # closes the dropdown, nothing else
            page.wait_for_function(f"() => !({DROPDOWN_OPEN_JS})()", timeout=TIMEOUT_MS)
            page.keyboard.press("Escape")  # now it stops
            _fault_then_reset(page, source)
            assert source.sent.count("estop") == 1, source.sent

            assert page.evaluate(FOCUS_TEXT_BOX_JS)
            page.keyboard.press("Escape")  # leaves the text box, nothing else
            page.wait_for_function(f"() => !({TEXT_BOX_FOCUSED_JS})()", timeout=TIMEOUT_MS)
            page.keyboard.press("Escape")
            _fault_then_reset(page, source)
            assert source.sent.count("estop") == 2, source.sent
    finally:
        handle.stop()
        source.close()


def test_space_stops_and_never_clicks_the_focused_button(shared_chromium: Any) -> None:
    source = CountingSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(width=1366, height=768, browser=shared_chromium) as browsers:
            page = open_dashboard(browsers.new_context(), handle.port)
            _phase_is(page, "IDLE")
            assert page.evaluate(FOCUS_START_JS)
            page.keyboard.press(" ")
            _fault_then_reset(page, source)
            source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime",
                         "params": {"run": {"duration": 30.0}}})
            _phase_is(page, "RUNNING")
            page.keyboard.press(" ")  # while running, the focus on the page's body
            _fault_then_reset(page, source)
            assert source.sent.count("estop") == 2, source.sent
            assert [c for c in source.sent if c == "start"] == ["start"], source.sent  # only the test's own
    finally:
        handle.stop()
        source.close()


def test_disconnected_banner_when_the_server_is_killed(shared_chromium: Any) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    server = subprocess.Popen([sys.executable, "-u", "-m", "web.dashboard", "--port", "0"], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        port = None
        assert server.stdout is not None
        for line in server.stdout:
            match = re.search(r"flexarm dashboard on http://127\.0\.0\.1:(\d+)/", line)
            if match:
                port = int(match.group(1))
                break
        assert port is not None, "the dashboard did not say its port"
        with chromium(width=1366, height=768, browser=shared_chromium) as browsers:
            page = open_dashboard(browsers.new_context(), port)
            disconnected = page.locator("[data-testid=banner-disconnected]")
            assert not disconnected.is_visible()
            server.kill()  # SIGKILL: no goodbye to the page
            server.wait(30)
            disconnected.wait_for(state="visible", timeout=TIMEOUT_MS)
            assert "DISCONNECTED" in disconnected.inner_text()
            assert _estop_in_view(page)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(30)

"""Issue 11 (b), safety you can see, in headless Chromium: the e-stop by its key (Esc) while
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
from web.safety import ESTOP_LABEL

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


def test_estop_by_key_while_idle_and_while_running() -> None:
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(width=1366, height=768) as browsers:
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
    i.offsetParent && !i.disabled && !i.readOnly && (i.type === 'text' || i.type === 'number'));
  if (!box) return false;
  box.focus();
  return document.activeElement === box;
}"""
OPEN_DROPDOWN_JS = """() => {
  const select = [...document.querySelectorAll('input')].find(i =>
    i.offsetParent && !i.disabled && i.getAttribute('aria-haspopup') === 'listbox');
  if (!select) return false;
  select.click();
  select.focus();
  return document.activeElement === select;
}"""


def test_estop_key_works_while_a_text_box_or_a_dropdown_has_the_focus() -> None:
    """Found while testing the records folder: with a control focused, viser's command hotkey never
    fired (the control took the key), so Esc did nothing while the operator was typing a value."""
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(width=1366, height=768) as browsers:
            page = open_dashboard(browsers.new_context(), handle.port)
            _phase_is(page, "IDLE")
            for focus_js in (FOCUS_TEXT_BOX_JS, OPEN_DROPDOWN_JS):
                source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime",
                             "params": {"run": {"duration": 30.0}}})
                _phase_is(page, "RUNNING")
                wait_for(lambda: abs(source.snapshot()["u"]) > 1e-3, timeout_s=30, what="the motor driven")
                assert page.evaluate(focus_js), focus_js
                page.keyboard.press("Escape")
                _phase_is(page, "FAULT")
                assert source.snapshot()["u"] == 0.0
                source.send({"type": "reset"})
                _phase_is(page, "IDLE")
    finally:
        handle.stop()
        source.close()


def test_disconnected_banner_when_the_server_is_killed() -> None:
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
        with chromium(width=1366, height=768) as browsers:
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

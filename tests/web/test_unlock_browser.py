"""Operator unlock in headless Chromium: with a token checker the dashboard opens read-only,
a wrong token keeps it so, the right one enables this browser's controls."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.web.test_dashboard_browser import BUTTONS, TIMEOUT_MS, open_dashboard
from web.browser import chromium_available, chromium_context, wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.fake_source import FakeSource
from web.safety import ESTOP_LABEL

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
TOKEN = "dashboard-token-0123456789"


@pytest.fixture
def guarded() -> Iterator[tuple[DashboardHandle, list[str]]]:
    tried: list[str] = []

    def check(candidate: str) -> bool:  # the dashboard only ever gets this yes/no
        tried.append(candidate)
        return candidate == TOKEN

    source = FakeSource(speed=1.0, pause_at=1.2)
    handle = start_dashboard(source, host="127.0.0.1", port=0, check_token=check)
    yield handle, tried
    handle.stop()
    source.close()


def _enter(page: Any, token: str) -> None:
    # viser's labels are not <label for=...>: the field is the first input after its label text
    field = page.locator("xpath=//*[text()='Operator token']/following::input[1]")
    field.fill(token)
    field.press("Enter")  # viser sends a text field's value on change/blur
    page.get_by_role("button", name="Unlock controls", exact=True).click()


def test_controls_unlock_only_with_the_right_token(guarded: tuple[DashboardHandle, list[str]],
                                                   shared_chromium: Any) -> None:
    handle, tried = guarded
    with chromium_context(browser=shared_chromium) as context:
        page = open_dashboard(context, handle.port)
        page.wait_for_function("() => document.body.innerText.includes('Viewer mode')", timeout=TIMEOUT_MS)
        for label in BUTTONS:  # a viewer's e-stop stays enabled: any session may stop the arm
            assert page.get_by_role("button", name=label, exact=True).is_disabled() == (label != ESTOP_LABEL), label
        _enter(page, "not-the-token")
        wait_for(lambda: tried == ["not-the-token"], timeout_s=30, what="the wrong token to be checked")
        page.wait_for_function("() => document.body.innerText.includes('Wrong token')", timeout=TIMEOUT_MS)
        for label in BUTTONS:
            assert page.get_by_role("button", name=label, exact=True).is_disabled() == (label != ESTOP_LABEL), label
        _enter(page, TOKEN)
        wait_for(lambda: tried[-1:] == [TOKEN], timeout_s=30, what="the right token to be checked")
        wait_for(lambda: page.get_by_role("button", name="Start", exact=True).is_enabled(),
                 timeout_s=30, what="Start enabled after unlock")
        assert page.get_by_role("button", name=ESTOP_LABEL, exact=True).is_enabled()
        assert not page.evaluate("() => document.body.innerText.includes('Viewer mode')")

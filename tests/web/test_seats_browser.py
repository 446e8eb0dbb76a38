"""A class on the dashboard in headless Chromium, against a real server with two seats: each seat's
URL shows that seat's arm alone, and the instructor's browser lists every seat."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from server.settings import Settings
from tests.server.conftest import LiveServer
from tests.server.serverproc import free_port
from tests.web.test_dashboard_browser import PLOTS_READY_JS, TIMEOUT_MS, phase_text
from web.browser import chromium, chromium_available, wait_for
from web.safety import ESTOP_LABEL

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
TOKEN = "operator-token-for-seat-browser-0123456789"
OPERATOR = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def classroom(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(Settings(data_dir=tmp_path_factory.mktemp("class"), seats=2, class_seed=7,
                                 operator_token=TOKEN, dashboard_port=free_port())).start()
    yield server
    server.client.post("/api/class/stop", headers=OPERATOR)
    server.stop()


def _listing(server: LiveServer) -> list[dict[str, Any]]:
    response = server.client.get("/api/class", headers=OPERATOR)
    assert response.status_code == 200, response.text
    seats: list[dict[str, Any]] = response.json()["seats"]
    return seats


def _open(context: Any, url: str) -> Any:
    page = context.new_page()
    page.goto(url)
    page.wait_for_function(PLOTS_READY_JS, timeout=TIMEOUT_MS)
    page.get_by_role("button", name=ESTOP_LABEL, exact=True).wait_for(timeout=TIMEOUT_MS)
    return page


def _text(page: Any) -> str:
    return str(page.evaluate("() => document.body.innerText"))


def _wait_phase(page: Any, phase: str) -> None:
    """Until the page's status line shows ``phase``."""
    page.wait_for_function("(phase) => document.querySelector('[data-testid=phase]')?.innerText.toLowerCase()"
                           ".includes(phase)", arg=phase, timeout=TIMEOUT_MS)


def _seat_state(server: LiveServer, token: str) -> str:
    state: str = server.client.get("/api/state", headers={"Authorization": f"Bearer {token}"}).json()["phase"]
    return state


def test_each_seat_shows_its_own_arm_and_the_instructor_lists_them(classroom: LiveServer, shared_chromium: Any) -> None:
    one, two = _listing(classroom)
    dashboard = f"http://127.0.0.1:{classroom.app.state.dashboard.port}"
    for seat in (one, two):  # the class's URL is the seat's live view, the plain page beside it
        assert seat["url"].startswith(f"{dashboard}/seat/") and seat["token"] in seat["url"], seat["url"]
        assert seat["page_url"].startswith(f"{classroom.url}/seat/{seat['id']}?token="), seat["page_url"]
    assert httpx.get(f"{dashboard}/seat/not-a-seat-secret", timeout=10).status_code == 404  # a wrong secret

    with chromium(width=1600, height=900, browser=shared_chromium) as browsers:
        page_one = _open(browsers.new_context(), one["url"])
        page_two = _open(browsers.new_context(), two["url"])
        for page, mine, other in ((page_one, one, two), (page_two, two, one)):
            label = page.locator("[data-testid=seat-label]").inner_text(timeout=TIMEOUT_MS)
            assert label.startswith(mine["id"]) and other["id"] not in label, label
            text = _text(page)
            assert "tip mass (kg)" not in text.splitlines()  # the hidden mass has no slider on a seat's page
            assert other["token"] not in page.content() and "Class overview" not in text
            _wait_phase(page, "idle")

        # a run started on seat one's page runs seat one's arm, and only seat one's page shows it; 120 s
        # long (its page's Run setup slider's maximum, which the page shows), so it is still running when the
        # e-stop below is checked on a loaded machine (60 s ran out at load 20); the server's stop ends it
        patched = classroom.client.patch("/api/params", json={"run": {"duration": 120.0}},
                                         headers={"Authorization": f"Bearer {one['token']}"})
        assert patched.status_code == 200, patched.text
        duration = page_one.locator("xpath=//*[text()='duration (s)']/following::input[1]")
        wait_for(lambda: duration.input_value() == "120", timeout_s=30, what="seat one's page to show its duration")
        page_one.get_by_role("button", name="Start", exact=True).click()
        wait_for(lambda: _seat_state(classroom, one["token"]) == "running", timeout_s=30,
                 what="seat one's run to start from its page")
        _wait_phase(page_one, "running")
        assert _seat_state(classroom, two["token"]) == "idle"
        assert "idle" in phase_text(page_two).lower()
        assert classroom.client.get("/api/state").json()["phase"] == "idle"  # nor the ordinary arm
        # what the seat's views are fed has no hidden mass and no truth while it runs
        found = classroom.app.state.dashboard._dashboard.classroom.directory.seat_of(one["token"])
        assert found is not None and found[0] == one["id"]
        snap = found[1].snapshot()
        assert snap["phase"] == "running" and "tip_mass" not in snap["params"]["plant"], snap["params"]["plant"]
        assert snap["omega0_true"] is None and found[1].comparison() is None

        # the instructor: the printed URL's session, then the operator token unlocks the overview
        instructor = _open(browsers.new_context(), classroom.app.state.access.url_with_token(f"{dashboard}/"))
        assert "Class overview" not in _text(instructor)  # a viewer never sees the class
        field = instructor.locator("xpath=//*[text()='Operator token']/following::input[1]")
        field.fill(TOKEN)
        field.press("Enter")
        instructor.get_by_role("button", name="Unlock controls", exact=True).click()
        rows = {seat["id"]: instructor.locator(f"[data-testid=overview-{seat['id']}]") for seat in (one, two)}
        rows[one["id"]].wait_for(timeout=TIMEOUT_MS)
        instructor.wait_for_function(
            f"() => document.querySelector('[data-testid=overview-{one['id']}]')?.innerText.includes('running')",
            timeout=TIMEOUT_MS)
        assert "idle" in rows[two["id"]].inner_text()
        # each row's link opens that seat's live view
        link = rows[two["id"]].get_by_role("link", name="open").get_attribute("href")
        assert link == two["url"][len(dashboard):], link
        # a seat's page e-stops its own arm (in any state), not another seat's
        before = _seat_state(classroom, one["token"])
        page_two.get_by_role("button", name=ESTOP_LABEL, exact=True).click()
        wait_for(lambda: _seat_state(classroom, two["token"]) == "fault", timeout_s=30,
                 what="seat two's e-stop from its page")
        assert _seat_state(classroom, one["token"]) == before == "running"
        _wait_phase(page_two, "fault")

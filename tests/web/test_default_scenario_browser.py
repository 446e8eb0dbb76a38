"""The dashboard of a fresh server, in headless Chromium: idle, its status names the next run as the
Scenario dropdown does (the named default scenario, not "custom"), and Start runs that scenario."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from flexarm_core import config_to_nested, scenario_config
from flexarm_core.config.scenarios import DEFAULT_SCENARIO
from server.dashboard_source import LabDashboardSource
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.web.test_records_browser import TIMEOUT_MS, open_dashboard
from web.browser import chromium, chromium_available
from web.dashboard import DashboardHandle, start_dashboard

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(900),  # a software-WebGL page on 2 cores shared with other work
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]


@pytest.fixture
def fresh(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, DashboardHandle]]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("default-scenario"))).start()
    source = LabDashboardSource(server.lab)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield server, handle
    handle.stop()
    source.close()
    server.stop()


def test_idle_status_and_dropdown_name_the_default_scenario_and_start_runs_it(
    fresh: tuple[LiveServer, DashboardHandle],
    shared_chromium: Any,
) -> None:
    server, handle = fresh
    with chromium(browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        labels = page.locator("[data-testid=run-labels]")
        labels.wait_for(timeout=TIMEOUT_MS)
        assert labels.inner_text() == f"no run yet · next: {DEFAULT_SCENARIO}"
        # viser's labels are not <label for=...>: the dropdown's field is the first input after its label
        dropdown = page.locator("xpath=//*[text()='Scenario']/following::input[1]")
        assert dropdown.input_value() == DEFAULT_SCENARIO
        page.get_by_role("button", name="Start", exact=True).click()
        run_id = wait_for(lambda: server.state()["run_id"], timeout_s=60, what="the run to start")
        record = server.wait_run_end(run_id)
    assert record["status"] == "finished", record["fault_reason"]
    assert record["scenario"] == DEFAULT_SCENARIO
    assert record["params"] == config_to_nested(scenario_config(DEFAULT_SCENARIO))  # the page changed nothing

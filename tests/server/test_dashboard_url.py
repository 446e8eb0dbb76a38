"""Every way to the dashboard says its right URL: viser's own start-up box (whose URL has no
session secret) is not printed, the API's root page links the dashboard with its secret only for
a request allowed to know it and otherwise says where the URL is, and the dashboard's 403 page
says where the right URL is (the ``flexarm serve`` output)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from server.api.app import create_app
from server.api.origin import AccessPolicy
from server.dashboard import dashboard_gate
from server.settings import Settings
from web.dashboard import start_dashboard
from web.fake_source import FakeSource
from web.gate import HandshakeRequest

TOKEN = "browser-session-token-for-tests-0123"
OPERATOR = "operator-token-for-tests-4567"
DASH_PORT = 18999  # never bound: the root page only reads the handle's port


def test_viser_start_up_box_is_not_printed(capfd: pytest.CaptureFixture[str]) -> None:
    source = FakeSource()
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        out, err = capfd.readouterr()
    finally:
        handle.stop()
        source.close()
    assert f":{handle.port}" not in out + err, out + err  # no URL without the secret


@pytest.fixture
def root_client(tmp_path: Path) -> TestClient:
    """The app, its lifespan not run: the root page only needs a dashboard handle's port."""
    app = create_app(Settings(data_dir=tmp_path, browser_token=SecretStr(TOKEN), operator_token=SecretStr(OPERATOR)))
    app.state.dashboard = SimpleNamespace(port=DASH_PORT)
    return TestClient(app, base_url="http://127.0.0.1:8000")


def test_root_page_links_the_dashboard_with_its_secret_only_for_who_may_know_it(root_client: TestClient) -> None:
    anyone = root_client.get("/").text
    assert TOKEN not in anyone
    assert f'href="http://127.0.0.1:{DASH_PORT}/"' not in anyone  # a link that only leads to a 403
    assert "flexarm serve" in anyone and "flexarm: dashboard" in anyone  # where the URL is instead
    operator = root_client.get("/", headers={"Authorization": f"Bearer {OPERATOR}"}).text
    assert f'href="http://127.0.0.1:{DASH_PORT}/?token={TOKEN}"' in operator
    assert TOKEN not in root_client.get("/", headers={"Authorization": "Bearer not-the-token"}).text
    opened = root_client.get(f"/?token={TOKEN}", follow_redirects=False)  # the printed "open" URL
    assert opened.status_code == 303
    session = root_client.get("/", headers={"Cookie": opened.headers["set-cookie"].split(";")[0]}).text
    assert f'href="http://127.0.0.1:{DASH_PORT}/?token={TOKEN}"' in session


def test_the_dashboards_403_page_says_where_the_right_url_is() -> None:
    gate = dashboard_gate(AccessPolicy(bind_host="127.0.0.1", session_token=TOKEN))
    browser = {"host": ["127.0.0.1:8080"], "sec-fetch-site": ["none"], "sec-fetch-mode": ["navigate"]}
    answer = gate(HandshakeRequest(path="/", query="", headers=browser, websocket=False))
    assert answer is not None and answer.status == 403
    page = answer.body.decode()
    assert "flexarm: dashboard" in page and "?token=" in page and "flexarm serve" in page, page
    assert TOKEN not in page

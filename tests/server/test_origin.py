"""Cross-origin protection (issue 10, finding 1): a foreign Origin and a foreign Host are refused
on every REST route and on both websockets, a browser changes state only in the session of the
printed URL, scripts without Origin work as before, and the printed dashboard URL opens in
headless Chromium while another site's page cannot drive the arm."""

from __future__ import annotations

import http.server
import re
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute
from starlette.routing import Mount, Route

from server.api.origin import AccessPolicy
from server.settings import Settings
from tests.server.conftest import LiveServer

EVIL_ORIGIN = "http://evil.example"
REBOUND_HOST = "rebind.attacker.example"
RUN_ID = "20260101T000000-abcdef"  # the shape run ids must have; no such run exists
TOKEN = "browser-session-token-for-tests-0123"
#: the page loads in software WebGL; 145 s were seen on 2 loaded cores (7 test sessions at once)
BROWSER_MS = 300_000


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """The API and the dashboard (through the server's own wiring), browser secret known."""
    settings = Settings(data_dir=tmp_path_factory.mktemp("origin"), dashboard_port=free_port(),
                        browser_token=TOKEN)
    server = LiveServer(settings).start()
    server.dashboard_port = server.app.state.dashboard.port  # type: ignore[attr-defined]
    yield server
    server.stop()


def all_routes(routes: list[Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(full path, route) of every route, into included routers (FastAPI 0.16x keeps them as
    ``_IncludedRouter`` with the original router and its prefix)."""
    for route in routes:
        included = getattr(route, "original_router", None)
        if included is not None:
            yield from all_routes(included.routes, prefix + route.include_context.prefix)
        else:
            yield prefix + getattr(route, "path", ""), route


def fill(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "x", path.replace("{run_id}", RUN_ID))


def requests_for_every_route(server: LiveServer) -> list[tuple[str, str]]:
    """(method, path) of every HTTP route the app has, path parameters filled in; a new route
    is covered without touching this test."""
    found: list[tuple[str, str]] = []
    for full, route in all_routes(server.app.routes):
        if isinstance(route, APIRoute) or type(route) is Route:
            found += [(method, fill(full)) for method in sorted(route.methods or ()) if method != "HEAD"]
        elif isinstance(route, Mount):
            found.append(("GET", f"{full}/swagger-ui.css"))
    schema = server.client.get("/openapi.json").json()["paths"]  # the walk misses none of these
    listed = {(m.upper(), fill(p)) for p, ops in schema.items() for m in ops}
    assert listed <= set(found), listed - set(found)
    return found


def run_count(server: LiveServer) -> int:
    runs = server.client.get("/api/runs").json()
    listed = runs if isinstance(runs, list) else next(v for v in runs.values() if isinstance(v, list))
    return len(listed)


def websocket_paths(server: LiveServer) -> list[str]:
    return [full for full, route in all_routes(server.app.routes) if isinstance(route, APIWebSocketRoute)]


def handshake(port: int, path: str, headers: dict[str, str]) -> tuple[int, str]:
    """A raw websocket opening handshake (so Host and Origin are exactly what the test says);
    returns the status code and the answer's text."""
    lines = [f"GET {path} HTTP/1.1", "Upgrade: websocket", "Connection: Upgrade",
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13",
             "Sec-WebSocket-Protocol: viser-v1.1.1",
             *(f"{k}: {v}" for k, v in headers.items())]
    with socket.create_connection(("127.0.0.1", port), timeout=20) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        answer = b""
        while b"\r\n\r\n" not in answer:
            chunk = sock.recv(65536)
            if not chunk:
                break
            answer += chunk
        if not answer.startswith(b"HTTP/1.1 101"):  # read the body of a refusal too
            sock.settimeout(2)
            try:
                while chunk := sock.recv(65536):
                    answer += chunk
            except (TimeoutError, ConnectionResetError):
                pass
    text = answer.decode("latin-1")
    return int(text.split()[1]), text


def test_every_rest_route_refuses_a_foreign_origin_and_a_foreign_host(served: LiveServer) -> None:
    before = served.state()["phase"], served.client.get("/api/params").json()
    routes = requests_for_every_route(served)
    assert ("POST", "/api/run/start") in routes and ("GET", "/docs") in routes and len(routes) > 15
    for method, path in routes:
        for headers, says in (({"Origin": EVIL_ORIGIN}, "FLEXARM_ALLOWED_ORIGINS"),
                              ({"Origin": "null"}, "FLEXARM_ALLOWED_ORIGINS"),
                              ({"Host": REBOUND_HOST}, "FLEXARM_ALLOWED_HOSTS"),
                              ({"Host": f"{REBOUND_HOST}:{served.port}",
                                "Origin": f"http://{REBOUND_HOST}:{served.port}"}, "FLEXARM_ALLOWED_HOSTS")):
            response = served.client.request(method, path, headers=headers)
            assert response.status_code == 403, (method, path, headers, response.text)
            assert says in response.json()["detail"], (method, path, response.text)
    assert (served.state()["phase"], served.client.get("/api/params").json()) == before


def test_both_websockets_refuse_a_foreign_origin_and_a_foreign_host(served: LiveServer) -> None:
    assert websocket_paths(served) == ["/api/stream"]
    targets = [(served.port, f"{path}?rate_hz=10") for path in websocket_paths(served)]
    targets.append((served.dashboard_port, "/"))  # type: ignore[attr-defined]
    for port, path in targets:
        own = f"127.0.0.1:{port}"
        for headers, says in (({"Host": own, "Origin": EVIL_ORIGIN}, "FLEXARM_ALLOWED_ORIGINS"),
                              ({"Host": own, "Origin": "null"}, "FLEXARM_ALLOWED_ORIGINS"),
                              ({"Host": REBOUND_HOST, "Origin": f"http://{REBOUND_HOST}"}, "FLEXARM_ALLOWED_HOSTS"),
                              ({"Host": f"{REBOUND_HOST}:{port}"}, "FLEXARM_ALLOWED_HOSTS")):
            status, text = handshake(port, path, headers)
            assert status == 403, (port, path, headers, text)
            assert says in text, text
        # a script (no Origin) and the server's own page (same origin) still connect
        assert handshake(port, path, {"Host": own})[0] == 101
    dport = served.dashboard_port  # type: ignore[attr-defined]
    own = f"127.0.0.1:{dport}"
    # the dashboard's websocket carries every button: a browser needs the session
    status, text = handshake(dport, "/", {"Host": own, "Origin": f"http://{own}"})
    assert status == 403 and "session" in text
    assert handshake(dport, f"/?token={TOKEN}", {"Host": own, "Origin": f"http://{own}"})[0] == 101
    assert handshake(dport, "/?token=not-the-token", {"Host": own, "Origin": f"http://{own}"})[0] == 403
    assert handshake(served.port, "/api/stream", {"Host": f"127.0.0.1:{served.port}",
                                                  "Origin": f"http://127.0.0.1:{served.port}"})[0] == 101


def test_scripts_without_origin_keep_working(served: LiveServer) -> None:
    for path in ("/api/health", "/api/state", "/api/params", "/api/runs", "/docs", "/"):
        assert served.client.get(path).status_code == 200, path
    response = served.client.post("/api/run/start", json={"mode": "fast", "duration_s": 0.1})
    assert response.status_code == 200, response.text
    served.wait_run_status(response.json()["run_id"], {"finished"})
    assert served.client.patch("/api/params", json={}).status_code == 200


def test_a_browser_changes_state_only_in_the_session_of_the_printed_url(served: LiveServer) -> None:
    own = {"Origin": served.url}
    assert served.client.get("/api/state", headers=own).status_code == 200  # reading needs no session
    for headers in (own, {"Sec-Fetch-Site": "same-origin", "Sec-Fetch-Mode": "cors"}):
        refused = served.client.post("/api/run/stop", headers=headers)
        assert refused.status_code == 403 and "?token=" in refused.json()["detail"], refused.text
    assert served.client.get("/?token=not-the-token").status_code == 403
    with httpx.Client(base_url=served.url) as browser:  # its own cookie jar
        opened = browser.get(f"/docs?token={TOKEN}", follow_redirects=False)
    assert opened.status_code == 303 and opened.headers["location"] == "/docs"
    cookie = opened.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and TOKEN not in cookie
    name, value = cookie.split(";")[0].split("=", 1)
    assert name == f"flexarm-session-{served.port}"
    session = {**own, "Cookie": f"{name}={value}"}
    response = served.client.post("/api/run/stop", headers=session)
    assert response.status_code == 409, response.text  # through the checks: no run to stop
    assert served.client.post("/api/run/stop", headers={**own, "Cookie": f"{name}=forged"}).status_code == 403
    # the root page hands the dashboard's secret only to a browser in the session
    dash = served.dashboard_port  # type: ignore[attr-defined]
    assert f":{dash}/?token={TOKEN}" in served.client.get("/", headers=session).text
    assert TOKEN not in served.client.get("/").text and f":{dash}/" in served.client.get("/").text


def test_configured_names_and_origins_pass(tmp_path: Path) -> None:
    policy = AccessPolicy(bind_host="127.0.0.1", allowed_hosts=["arm.lab.example"],
                          allowed_origins=["https://proxy.lab.example"], session_token=TOKEN)

    def check(**headers: str) -> Any:
        return policy.check(method="POST", path="/api/run/stop", query="", websocket=False, needs_session=False,
                            headers={k.replace("_", "-"): [v] for k, v in headers.items()})

    assert check(host="arm.lab.example:8000") is None and check(host="ARM.lab.example.") is None
    assert check(host="[::1]:8000") is None and check(host="10.1.2.3:8000") is None  # no name to re-point
    assert check(host="localhost:8000", origin="http://localhost:8000") is None
    assert check(host="127.0.0.1:8000", origin="https://proxy.lab.example") is None
    assert check(host="127.0.0.1:8000", origin="http://127.0.0.1:8001").status == 403  # another port
    assert check(host="arm.lab.example.evil.example").status == 403
    assert check(host="127.0.0.1:80:80").status == 403
    settings = Settings(data_dir=tmp_path, allowed_hosts="a.example, b.example",  # type: ignore[arg-type]
                        allowed_origins="https://a.example")  # type: ignore[arg-type]
    assert settings.allowed_hosts == ["a.example", "b.example"] and settings.allowed_origins == ["https://a.example"]
    with pytest.raises(ValueError, match="is not an origin"):
        Settings(data_dir=tmp_path, allowed_origins=["a.example/path"])


EVIL_PAGE = """<!doctype html><title>evil</title><script>
window.results = {};
fetch("http://127.0.0.1:API/api/run/start", {method: "POST", mode: "no-cors"})
  .then(() => { window.results.post = "sent"; }, () => { window.results.post = "failed"; });
fetch("http://127.0.0.1:API/api/params", {method: "PATCH", headers: {"content-type": "application/json"},
  body: JSON.stringify({controller: {inner_pole: 21}})})
  .then(r => { window.results.patch = r.status; }, () => { window.results.patch = "failed"; });
const ws = new WebSocket("ws://127.0.0.1:DASH/", ["viser-v1.1.1"]);
ws.onopen = () => { window.results.ws = "open"; };
ws.onerror = () => { window.results.ws = "refused"; };
</script>"""


@pytest.mark.browser
@pytest.mark.timeout(900)  # two page loads at up to BROWSER_MS each on a loaded machine
def test_printed_dashboard_url_works_in_chromium_and_a_foreign_page_cannot_drive(
        served: LiveServer, shared_chromium: Any) -> None:
    from web.browser import chromium_available, chromium_context
    from web.safety import ESTOP_LABEL

    if not chromium_available():
        pytest.skip("needs /usr/bin/chromium and playwright")
    dport = served.dashboard_port  # type: ignore[attr-defined]
    page_html = EVIL_PAGE.replace("API", str(served.port)).replace("DASH", str(dport)).encode()

    class Evil(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("content-type", "text/html")
            self.end_headers()
            self.wfile.write(page_html)

        def log_message(self, *args: Any) -> None:
            pass

    evil = http.server.HTTPServer(("127.0.0.1", 0), Evil)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    before = served.client.get("/api/params").json(), run_count(served)
    try:
        with chromium_context(browser=shared_chromium) as context:
            plain = context.new_page()
            plain.goto(f"http://127.0.0.1:{dport}/", timeout=BROWSER_MS)  # without the secret: a page that says how
            assert "?token=" in plain.content()
            page = context.new_page()
            page.goto(served.app.state.access.url_with_token(f"http://127.0.0.1:{dport}/"), timeout=BROWSER_MS)
            page.get_by_role("button", name=ESTOP_LABEL, exact=True).wait_for(timeout=BROWSER_MS)
            assert "token=" not in page.url  # the secret does not stay in the address bar
            bad = context.new_page()  # another site, opened in the same browser (it has the session)
            bad.goto(f"http://localhost:{evil.server_address[1]}/", timeout=BROWSER_MS)
            bad.wait_for_function("() => window.results.post && window.results.patch && window.results.ws",
                                  timeout=BROWSER_MS)
            results = bad.evaluate("() => window.results")
    finally:
        evil.shutdown()
    assert results["ws"] == "refused" and results["patch"] == "failed", results
    assert (served.client.get("/api/params").json(), run_count(served)) == before  # no run started
    assert served.state()["phase"] != "running"

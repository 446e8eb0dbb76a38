"""The operator token: refused start off loopback, 401 on state changes without it, reads open,
constant-time compare, never logged."""

from __future__ import annotations

import logging
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from pydantic import SecretStr, ValidationError
from websockets.sync.client import connect

from server.api.auth import TokenChecker
from server.settings import Settings, is_loopback
from tests.server.conftest import LiveServer, settings_for

TOKEN = "operator-token-for-tests-0123456789"
GOOD = {"Authorization": f"Bearer {TOKEN}"}
STATE_CHANGES = [  # (method, path, json body): every state-changing route
    ("POST", "/api/run/start", {"mode": "fast", "duration_s": 0.1}),
    ("POST", "/api/run/stop", None), ("POST", "/api/run/estop", None), ("POST", "/api/run/reset", None),
    ("POST", "/api/run/payload", {"tip_mass_kg": 0.03}), ("POST", "/api/run/reidentify", None),
    ("PATCH", "/api/params", {"controller": {"omega0_initial": 11.0}}),
    ("POST", "/api/experiments", [{"duration_s": 0.1}]),
    ("POST", "/api/sweeps", {"seeds": 1}),
    ("POST", "/api/jobs/{job_id}/cancel", None), ("DELETE", "/api/jobs/{job_id}", None),
    ("PATCH", "/api/class/seats/{seat_id}", {"student": "Ada"}), ("POST", "/api/class/seats/{seat_id}/reset", None),
    ("POST", "/api/class/stop", None), ("POST", "/api/lab/answers", {"answers": {"omega0": 15.0}}),
    ("POST", "/api/rig/queue", None), ("DELETE", "/api/rig/queue", None), ("POST", "/api/rig/run", {}),
    ("POST", "/api/rig/estop", None), ("POST", "/api/rig/reset", None),
]


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("guarded"), operator_token=TOKEN)).start()
    yield server
    server.stop()


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.20", "arm.lab.example"])
def test_non_loopback_bind_needs_a_token(host: str, tmp_path: Path) -> None:
    with pytest.raises(ValidationError, match="needs an operator token"):
        Settings(host=host, data_dir=tmp_path)
    assert Settings(host=host, data_dir=tmp_path, operator_token=TOKEN).operator_token is not None


def test_token_from_the_environment_and_loopback_stays_open(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for host in ("127.0.0.1", "127.3.2.1", "::1", "[::1]", "localhost"):
        assert is_loopback(host) and Settings(host=host, data_dir=tmp_path).operator_token is None
    monkeypatch.setenv("FLEXARM_OPERATOR_TOKEN", TOKEN)
    settings = Settings(host="0.0.0.0", data_dir=tmp_path)
    assert settings.operator_token is not None and settings.operator_token.get_secret_value() == TOKEN
    assert TOKEN not in repr(settings) and TOKEN not in str(settings.model_dump())
    monkeypatch.setenv("FLEXARM_OPERATOR_TOKEN", "short")
    with pytest.raises(ValidationError, match="at least 16"):  # MIN_TOKEN_CHARS
        Settings(data_dir=tmp_path)


def test_serve_refuses_to_start_off_loopback_without_a_token(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "server.cli", "serve", "--host", "0.0.0.0", "--port", "0",
                           "--data-dir", str(tmp_path), "--dashboard-port", "0"],
                          capture_output=True, text=True, timeout=60,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "PYTHONPATH": str(Path.cwd())})
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "needs an operator token" in proc.stderr and "--operator-token" in proc.stderr


def test_every_state_changing_route_declares_the_operator_token(guarded: LiveServer) -> None:
    # the OpenAPI schema lists the HTTPBearer scheme on exactly the routes with require_operator
    paths = guarded.client.get("/openapi.json").json()["paths"]
    changing = {(method.upper(), path): op for path, ops in paths.items() for method, op in ops.items()
                if path.startswith("/api") and method != "get"}
    assert {(m, p) for m, p, _ in STATE_CHANGES} == set(changing)  # the list above is complete
    for key, op in changing.items():
        assert op.get("security") == [{"HTTPBearer": []}], key
    reads = [op for path, ops in paths.items() for method, op in ops.items()
             if method == "get" and not path.startswith(("/api/class", "/api/rig/queue"))]
    assert reads and not any(op.get("security") for op in reads)
    # the class's listing and archive hold every seat's secret and record: the instructor's reads
    instructor = [op for path, ops in paths.items() for op in ops.values() if path.startswith("/api/class")]
    assert len(instructor) == 6 and all(op.get("security") == [{"HTTPBearer": []}] for op in instructor)


@pytest.mark.parametrize(("method", "path", "body"), STATE_CHANGES)
def test_state_changes_need_the_token(guarded: LiveServer, method: str, path: str, body: object) -> None:
    before = guarded.state()["phase"], guarded.client.get("/api/params").json()
    unicode = "Bearer ünïcødé-tøken-0123456789".encode()
    for headers in ({}, {"Authorization": "Bearer wrong-token-wrong-token"}, {"Authorization": f"Basic {TOKEN}"},
                    {"Authorization": f"Bearer {TOKEN}x"}, {"Authorization": unicode}):
        response = guarded.client.request(method, path, json=body, headers=headers)
        assert response.status_code == 401, (headers, response.text)
        assert "operator token" in response.json()["detail"]
        assert response.headers["www-authenticate"] == "Bearer"
        assert TOKEN not in response.text
    assert (guarded.state()["phase"], guarded.client.get("/api/params").json()) == before


def test_reads_stay_open_and_the_token_opens_changes(guarded: LiveServer) -> None:
    for path in ("/api/health", "/api/state", "/api/params", "/api/params/specs", "/api/scenarios", "/api/runs",
                 "/openapi.json"):
        assert guarded.client.get(path).status_code == 200, path
    with connect(f"{guarded.ws_url}/api/stream?rate_hz=20", open_timeout=10) as ws:
        assert '"telemetry"' in ws.recv(timeout=10)
    response = guarded.client.post("/api/run/start", json={"mode": "fast", "duration_s": 0.2}, headers=GOOD)
    assert response.status_code == 200, response.text
    guarded.wait_run_status(response.json()["run_id"], {"finished"})
    patched = guarded.client.patch("/api/params", json={"controller": {"omega0_initial": 11.0}}, headers=GOOD)
    assert patched.status_code == 200 and patched.json()["controller"]["omega0_initial"] == 11.0


def test_the_token_is_never_logged(guarded: LiveServer) -> None:
    records: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record)

    handler = Keep(level=logging.DEBUG)
    loggers = [logging.getLogger(n) for n in ("", "uvicorn", "uvicorn.access", "uvicorn.error", "server", "fastapi")]
    saved = [lg.level for lg in loggers]
    for lg in loggers:
        lg.addHandler(handler)
        lg.setLevel(logging.DEBUG)
    try:
        guarded.client.post("/api/run/reidentify", headers={"Authorization": f"Bearer {TOKEN}-bad"})
        guarded.client.patch("/api/params", json={}, headers=GOOD)
    finally:
        for lg, level in zip(loggers, saved, strict=True):
            lg.removeHandler(handler)
            lg.setLevel(level)
    assert any("/api/params" in r.getMessage() for r in records)  # the access log did see the requests
    assert not any(TOKEN in r.getMessage() or TOKEN in str(r.args) for r in records)


def test_checker_compares_in_constant_time_and_hides_the_token() -> None:
    check = TokenChecker(SecretStr(TOKEN))
    assert check(TOKEN) and not check(TOKEN[:-1]) and not check("") and not check("é" * 40)
    assert TOKEN not in repr(check)
    source = Path("server/api/auth.py").read_text()
    assert "hmac.compare_digest" in source and "==" not in source.split("class TokenChecker")[1]

"""Hand-written bad input through a real uvicorn: NaN and infinities (as strings and as the JSON
extensions Python's parser accepts), huge numbers, negative masses, right-half-plane poles,
sample times out of range, wrong types and oversize bodies. Each is a 4xx that names the
field, and the lab's state and parameters are unchanged afterwards."""

from __future__ import annotations

import socket
from typing import Any

import pytest

from server.api.limits import MAX_BODY_BYTES
from tests.server.conftest import LiveServer

HUGE_INT = "1" + "0" * 400  # 10**400: valid JSON, beyond float range
CASES: list[tuple[str, str, str, str]] = [  # method, path, raw JSON body, field the 422 names
    ("PATCH", "/api/params", '{"plant": {"tip_mass": NaN}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": Infinity}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": -Infinity}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": "NaN"}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": "Infinity"}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": 1e308}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": 1e400}}', "plant.tip_mass"),  # parses as inf
    ("PATCH", "/api/params", '{"plant": {"tip_mass": ' + HUGE_INT + "}}", "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": -0.03}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"controller": {"outer_pole": -5.0}}', "controller.outer_pole"),
    ("PATCH", "/api/params", '{"controller": {"inner_pole": -100.0}}', "controller.inner_pole"),
    ("PATCH", "/api/params", '{"run": {"sample_time": 1.0}}', "run.sample_time"),
    ("PATCH", "/api/params", '{"run": {"sample_time": 0}}', "run.sample_time"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": [0.03]}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": true}}', "plant.tip_mass"),
    ("PATCH", "/api/params", '{"plant": "heavy"}', "plant"),
    ("PATCH", "/api/params", "[1, 2]", "body"),
    ("PATCH", "/api/params", '{"plant": {"tip_mass": 0.0', "body"),  # truncated JSON
    ("POST", "/api/run/start", '{"duration_s": NaN}', "run.duration"),
    ("POST", "/api/run/start", '{"duration_s": "Infinity"}', "run.duration"),
    ("POST", "/api/run/start", '{"duration_s": ' + HUGE_INT + "}", "duration_s"),
    ("POST", "/api/run/start", '{"seed": NaN}', "seed"),
    ("POST", "/api/run/start", '{"seed": ' + HUGE_INT + "}", "seed"),
    ("POST", "/api/run/start", '{"seed": -1}', "seed"),
    ("POST", "/api/run/start", '{"seed": "zero"}', "seed"),
    ("POST", "/api/run/start", '{"mode": 7}', "mode"),
    ("POST", "/api/run/start", '{"params": {"run": {"sample_time": 1e-9}}}', "run.sample_time"),
    ("POST", "/api/run/start", '{"params": {"controller": {"outer_pole": -1}}}', "controller.outer_pole"),
    ("POST", "/api/run/payload", '{"tip_mass_kg": NaN}', "plant.tip_mass"),
    ("POST", "/api/run/payload", '{"tip_mass_kg": -0.01}', "plant.tip_mass"),
    ("POST", "/api/run/payload", '{"tip_mass_kg": "a lot"}', "tip_mass_kg"),
    ("POST", "/api/run/payload", "{}", "tip_mass_kg"),
    ("POST", "/api/experiments", '[{"seed": Infinity}]', "[0].seed"),
    ("POST", "/api/experiments", '[{}, {"params": {"plant": {"tip_mass": -1}}}]', "plant.tip_mass"),
    ("POST", "/api/experiments", '{"not": "a list"}', "body"),
]


def _snapshot(live: LiveServer) -> tuple[Any, ...]:
    state = live.state()
    return state["phase"], state["run_id"], state["fault_reason"], live.client.get("/api/params").json()


@pytest.mark.parametrize(("method", "path", "body", "field"), CASES, ids=[f"{c[1]}:{c[2][:40]}" for c in CASES])
def test_bad_input_is_a_422_naming_the_field(live: LiveServer, method: str, path: str, body: str,
                                             field: str) -> None:
    before = _snapshot(live)
    response = live.client.request(method, path, content=body, headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert isinstance(detail, list) and detail[0]["field"] == field, detail
    assert detail[0]["msg"].startswith(field)
    assert _snapshot(live) == before


def test_oversize_bodies_are_413_before_parsing(live: LiveServer) -> None:
    before = _snapshot(live)
    big = b'{"plant": {"tip_mass": 0.03, "x": "' + b"a" * MAX_BODY_BYTES + b'"}}'
    response = live.client.patch("/api/params", content=big, headers={"content-type": "application/json"})
    assert response.status_code == 413 and response.json()["detail"][0]["field"] == "body"

    def chunks() -> Any:  # no Content-Length: chunked, counted as it arrives
        for _ in range(MAX_BODY_BYTES // 65536 + 2):
            yield b" " * 65536

    response = live.client.patch("/api/params", content=chunks(), headers={"content-type": "application/json"})
    assert response.status_code == 413
    # a declared length far over the limit is refused without the body being sent at all
    with socket.create_connection(("127.0.0.1", live.port), timeout=10) as sock:
        sock.sendall(b"POST /api/experiments HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 10000000000\r\n\r\n")
        assert sock.recv(4096).startswith(b"HTTP/1.1 413")
    assert _snapshot(live) == before
    ok = live.client.patch("/api/params", content=b" " * 1000 + b"{}", headers={"content-type": "application/json"})
    assert ok.status_code == 200  # under the limit, whitespace and all

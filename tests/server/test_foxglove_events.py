"""The live Foxglove bridge publishes the run's events as the record does: a parameter change, a
payload change and the fault of an emergency stop, seen by an independent foxglove.websocket.v1
client (raw ``websockets``, ``struct``, ``json``, ``jsonschema``; nothing from server/live) and
compared with the run's MCAP record (the ``mcap`` package's reader) and ``GET /api/state``."""

from __future__ import annotations

import asyncio
import json
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import jsonschema
import pytest
import websockets

from tests.server.conftest import wait_for
from tests.server.exportcheck import read_mcap
from tests.server.serverproc import ServerProcess, free_port

SUBPROTOCOL = "foxglove.websocket.v1"
EVENTS = "/flexarm/events"
RUN_S = 60.0  # long enough never to end on its own: the emergency stop ends it
NEW_TIP_MASS = 0.05  # kg (paper-exp1 runs with 0.03)
PATCH = {"divergence": {"max_tip_error": 1.5}}  # a key that may change during a run


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    port = free_port()
    proc = ServerProcess(tmp_path_factory.mktemp("fgevents"), FLEXARM_FOXGLOVE_PORT=str(port))
    proc.foxglove_port = port  # type: ignore[attr-defined]
    yield proc
    proc.close()


async def _watch(server: ServerProcess) -> dict[str, Any]:
    uri = f"ws://127.0.0.1:{server.foxglove_port}"  # type: ignore[attr-defined]
    async with websockets.connect(uri, subprotocols=[SUBPROTOCOL], open_timeout=30) as ws:
        await ws.recv()  # serverInfo
        channels = {c["topic"]: c for c in json.loads(await ws.recv())["channels"]}
        subscribe = {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels[EVENTS]["id"]}]}
        await ws.send(json.dumps(subscribe))
        async with httpx.AsyncClient(base_url=server.url, timeout=30) as http:
            started = await http.post("/api/run/start", json={"scenario": "paper-exp1", "mode": "realtime",
                                                              "duration_s": RUN_S})
            assert started.status_code == 200, started.text
            run_id = started.json()["run_id"]
            events: list[tuple[int, dict[str, Any]]] = []

            async def until(kind: str) -> dict[str, Any]:
                while True:
                    frame = await asyncio.wait_for(ws.recv(), 30)
                    assert isinstance(frame, bytes)
                    opcode, sub_id, log_time = struct.unpack_from("<BIQ", frame)
                    assert (opcode, sub_id) == (0x01, 7)
                    events.append((log_time, json.loads(frame[13:])))
                    if events[-1][1]["type"] == kind:
                        return events[-1][1]

            await until("omega0_update")  # identified and retuned: the run is under way
            patched = await http.patch("/api/params", json=PATCH)
            assert patched.status_code == 200 and patched.headers["Flexarm-Applied-To"] == "run", patched.text
            await until("param_change")
            changed = await http.post("/api/run/payload", json={"tip_mass_kg": NEW_TIP_MASS})
            assert changed.status_code == 200, changed.text
            await until("payload_change")
            stopped = await http.post("/api/run/estop")
            assert stopped.status_code == 200, stopped.text
            await until("run_end")
            state = (await http.get("/api/state")).json()
            await asyncio.to_thread(wait_for, lambda: server.client.get(f"/api/runs/{run_id}").json()
                                    .get("summary") is not None, timeout_s=30, what="the record to close")
            mcap = await http.get(f"/api/runs/{run_id}/data.mcap")
            assert mcap.status_code == 200
    return {"events": events, "schema": json.loads(channels[EVENTS]["schema"]), "state": state,
            "mcap": mcap.content}


@pytest.fixture(scope="module")
def watched(server: ServerProcess) -> dict[str, Any]:
    return asyncio.run(_watch(server))


def _one(events: list[dict[str, Any]], kind: str) -> dict[str, Any]:
    found = [e for e in events if e["type"] == kind]
    assert len(found) == 1, (kind, found)
    return found[0]


def test_live_events_have_the_records_schema_and_times(watched: dict[str, Any]) -> None:
    for log_time, event in watched["events"]:
        jsonschema.validate(event, watched["schema"])
        assert log_time == round(event["t"] * 1e9)


def test_a_parameter_change_is_published_as_the_record_has_it(watched: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(watched["mcap"])
    recorded = read_mcap(path)["messages"][EVENTS]
    live = _one([e for _, e in watched["events"]], "param_change")
    assert live["changes"] == {"divergence.max_tip_error": 1.5}
    assert live == _one(recorded, "param_change")  # same time, changes and reason


def test_a_payload_change_is_published_with_its_tip_mass(watched: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(watched["mcap"])
    recorded = _one(read_mcap(path)["messages"][EVENTS], "payload_change")
    live = _one([e for _, e in watched["events"]], "payload_change")
    # m = c / (omega0^2 L^2) from the sampled true omega0: rounding of a sqrt and a division, ~1e-15
    assert live["tip_mass"] == pytest.approx(NEW_TIP_MASS, rel=1e-12)
    assert recorded["tip_mass"] == NEW_TIP_MASS
    # seen at the first sample a tick looked at after the change: not before it, within a few
    # ticks (20 ms at the stream's 50 Hz; 1 s allows a loaded machine)
    assert recorded["t"] <= live["t"] <= recorded["t"] + 1.0


def test_the_emergency_stops_fault_ends_the_live_run_as_api_state_says(watched: dict[str, Any],
                                                                        tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(watched["mcap"])
    recorded = _one(read_mcap(path)["messages"][EVENTS], "run_end")
    live = _one([e for _, e in watched["events"]], "run_end")
    state = watched["state"]
    assert state["phase"] == "fault" and state["fault_reason"]
    assert live["status"] == recorded["status"] == "fault"
    assert live["fault_reason"] == recorded["fault_reason"] == state["fault_reason"]
    assert [e["type"] for _, e in watched["events"]][-1] == "run_end"

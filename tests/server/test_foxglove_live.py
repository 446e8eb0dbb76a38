"""The live Foxglove bridge of a real ``flexarm serve``, read by an independent client.

The client is a raw ``websockets`` client speaking ``foxglove.websocket.v1`` as the protocol's
spec (github.com/foxglove/ws-protocol, docs/spec.md) says, with nothing from server/live:
serverInfo + advertise, subscribe, binary messageData frames (opcode 1, uint32 subscription id,
uint64 log time, payload) decoded with ``struct`` and ``json`` and validated with ``jsonschema``
against the advertised schema. What it receives is compared with ``GET /api/state`` and with
the run's MCAP record read by the ``mcap`` package.
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import jsonschema
import pytest
import websockets
from websockets.exceptions import InvalidStatus

from tests.server.exportcheck import read_mcap
from tests.server.serverproc import ServerProcess, free_port

SUBPROTOCOL = "foxglove.websocket.v1"
ALLOWED_ORIGIN = "https://app.foxglove.dev"  # the Foxglove web app, allowed by configuration below
RUN_S = 3.0  # a short realtime run: ~150 signal messages at the stream's 50 Hz


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    port = free_port()
    proc = ServerProcess(tmp_path_factory.mktemp("foxglove"), FLEXARM_FOXGLOVE_PORT=str(port),
                         FLEXARM_ALLOWED_ORIGINS=ALLOWED_ORIGIN)
    proc.foxglove_port = port  # type: ignore[attr-defined]
    yield proc
    out = proc.close()
    assert f"flexarm: foxglove    ws://127.0.0.1:{port}" in out, out  # the bound port is printed


def _uri(server: ServerProcess) -> str:
    return f"ws://127.0.0.1:{server.foxglove_port}"  # type: ignore[attr-defined]


def _decode(frame: bytes) -> tuple[int, int, Any]:
    opcode, sub_id, log_time = struct.unpack_from("<BIQ", frame)
    assert opcode == 0x01, f"not messageData: opcode {opcode}"
    return sub_id, log_time, json.loads(frame[13:])


async def _watch_run(server: ServerProcess) -> dict[str, Any]:
    """Connect, subscribe to every channel, start a realtime run, collect until its run_end."""
    async with websockets.connect(_uri(server), subprotocols=[SUBPROTOCOL], open_timeout=30) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        info = json.loads(await ws.recv())
        assert info["op"] == "serverInfo" and info["name"] == "flexarm"
        adv = json.loads(await ws.recv())
        assert adv["op"] == "advertise"
        channels = {c["id"]: c for c in adv["channels"]}
        sub_of = {100 + cid: cid for cid in channels}  # our own subscription ids
        await ws.send(json.dumps({"op": "subscribe",
                                  "subscriptions": [{"id": s, "channelId": c} for s, c in sub_of.items()]}))
        async with httpx.AsyncClient(base_url=server.url, timeout=30) as http:
            started = await http.post("/api/run/start", json={"scenario": "paper-exp1", "mode": "realtime",
                                                              "duration_s": RUN_S})
            assert started.status_code == 200, started.text
            run_id = started.json()["run_id"]
            got: dict[str, list[tuple[int, Any]]] = {}
            while True:
                frame = await asyncio.wait_for(ws.recv(), 30)
                assert isinstance(frame, bytes), f"unexpected text message {frame}"
                sub_id, log_time, payload = _decode(frame)
                topic = channels[sub_of[sub_id]]["topic"]
                got.setdefault(topic, []).append((log_time, payload))
                if payload.get("type") == "run_end":
                    break
            # the last sample arrives at the tick that sees the run over, with or before run_end
            state = (await http.get("/api/state")).json()
            mcap = await http.get(f"/api/runs/{run_id}/data.mcap")
            assert mcap.status_code == 200
    return {"channels": channels, "got": got, "state": state, "run_id": run_id, "mcap": mcap.content}


@pytest.fixture(scope="module")
def watched(server: ServerProcess) -> dict[str, Any]:
    return asyncio.run(_watch_run(server))


def test_the_live_channels_are_the_mcap_records_channels(watched: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(watched["mcap"])
    record = read_mcap(path)
    advertised = {c["topic"]: c for c in watched["channels"].values()}
    assert set(advertised) == set(record["schemas"])
    for topic, channel in advertised.items():
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
        assert json.loads(channel["schema"]) == record["schemas"][topic]
        assert channel["schemaName"] == record["schemas"][topic]["title"]


def test_every_message_decodes_against_its_advertised_schema(watched: dict[str, Any]) -> None:
    schemas = {c["topic"]: json.loads(c["schema"]) for c in watched["channels"].values()}
    assert set(watched["got"]) == set(schemas), "a message on every channel during a run with an identification"
    for topic, messages in watched["got"].items():
        for _, payload in messages:
            jsonschema.validate(payload, schemas[topic])


def test_live_samples_are_the_records_samples_and_the_last_is_api_state(watched: dict[str, Any],
                                                                       tmp_path: Path) -> None:
    signals = watched["got"]["/flexarm/signals"]
    # 50 Hz for 3 s is ~150: at least a third of that on a loaded 2-core machine, and never more
    # messages than the 1500 samples of the run
    assert RUN_S * 50 / 3 <= len(signals) <= RUN_S / 2e-3
    times = [payload["t"] for _, payload in signals]
    assert times == sorted(set(times)), "each sample once, in order"
    for log_time, payload in signals:
        assert log_time == round(payload["t"] * 1e9)
    # the newest sample after the run is what GET /api/state shows, value for value
    state, last = watched["state"], signals[-1][1]
    assert state["phase"] == "stopped" and state["run_id"] == watched["run_id"]
    for name, value in last.items():
        if name in state:
            assert state[name] == value, name
    assert last["t"] == pytest.approx(RUN_S - 2e-3, abs=1e-12)  # the run's last sample: t = duration - Ts
    # every live sample is the record's sample at that time, field for field
    path = tmp_path / "run.mcap"
    path.write_bytes(watched["mcap"])
    record = read_mcap(path)
    by_time = dict(zip(record["log_times"]["/flexarm/signals"], record["messages"]["/flexarm/signals"],
                       strict=True))
    for log_time, payload in signals:
        assert by_time[log_time] == payload, payload["t"]


def test_live_events_and_identifications_are_the_records(watched: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(watched["mcap"])
    record = read_mcap(path)
    events = [p for _, p in watched["got"]["/flexarm/events"]]
    types = [e["type"] for e in events]
    assert types[0] == "identification_start" and "omega0_update" in types and types[-1] == "run_end"
    recorded = record["messages"]["/flexarm/events"]
    for event in events:  # each live event is one of the record's, with the same fields
        match = [r for r in recorded if r["type"] == event["type"] and r["t"] == event["t"]]
        assert match, event
        for key, value in event.items():
            assert match[0].get(key) == pytest.approx(value, rel=1e-12) if isinstance(value, float) \
                else match[0].get(key) == value, (event["type"], key)
    windows = [p for _, p in watched["got"]["/flexarm/identifications"]]
    assert windows
    for live, rec in zip(windows, record["messages"]["/flexarm/identifications"], strict=False):
        assert {k: rec[k] for k in live} == live


async def _handshake(uri: str, *, host: str | None = None, origin: str | None = None,
                     subprotocols: list[str] | None = None) -> str:
    """The first message, or the HTTP status of a refused handshake (``"refused 403: reason"``)."""
    sock = socket.create_connection(("127.0.0.1", int(uri.rsplit(":", 1)[1])))
    target = f"ws://{host}:{uri.rsplit(':', 1)[1]}" if host else uri  # the Host header comes from the URI
    try:
        async with websockets.connect(target, sock=sock, origin=origin,  # type: ignore[arg-type]
                                      subprotocols=subprotocols or [SUBPROTOCOL], open_timeout=30) as ws:
            return str(await ws.recv())
    except InvalidStatus as exc:
        return f"refused {exc.response.status_code}: {exc.response.body.decode(errors='replace')}"


@pytest.mark.parametrize(("host", "origin", "why"), [
    (None, "https://evil.example", "Origin"),  # a page of another site
    (None, "null", "Origin"),  # a sandboxed frame or a file: page
    ("rebind.attacker.example", None, "Host"),  # DNS rebinding: the page's own name points at us
    ("rebind.attacker.example", "http://rebind.attacker.example", "Host"),
])
def test_a_page_from_elsewhere_is_refused(server: ServerProcess, host: str | None, origin: str | None,
                                          why: str) -> None:
    answer = asyncio.run(_handshake(_uri(server), host=host, origin=origin))
    assert answer.startswith("refused 403: ") and why in answer, answer


@pytest.mark.parametrize("origin", [None, "configured", "own"])
def test_scripts_the_servers_own_pages_and_configured_origins_get_in(server: ServerProcess,
                                                                     origin: str | None) -> None:
    sent = {None: None, "configured": ALLOWED_ORIGIN, "own": _uri(server).replace("ws://", "http://")}[origin]
    answer = asyncio.run(_handshake(_uri(server), origin=sent))
    assert json.loads(answer)["op"] == "serverInfo"


def test_a_client_without_the_subprotocol_is_refused(server: ServerProcess) -> None:
    answer = asyncio.run(_handshake(_uri(server), subprotocols=["chat"]))
    assert answer.startswith("refused 400"), answer

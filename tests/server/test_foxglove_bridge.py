"""The Foxglove bridge on its own (no loop): slow clients cost only themselves; protocol errors.

A fake ``poll`` numbers its messages, so a client can tell exactly which ones it missed.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import struct
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import pytest
import websockets
from websockets.asyncio.client import ClientConnection

from server.api.origin import AccessPolicy
from server.live.bridge import QUEUE_FRAMES, FoxgloveBridge
from server.live.protocol import Channel
from server.live.sampler import LiveMessage

SUBPROTOCOL = "foxglove.websocket.v1"
PAD = 8_000  # bytes per message: the kernel's socket buffers fill within seconds at RATE_HZ
RATE_HZ = 200.0  # ticks per second: > QUEUE_FRAMES / SEND_TIMEOUT_S, so a stalled client's queue overflows


class Counter:
    def __init__(self) -> None:
        self.n = 0

    def poll(self) -> list[LiveMessage]:
        self.n += 1
        return [LiveMessage("/count", self.n, json.dumps({"n": self.n, "pad": "x" * PAD}).encode())]


@asynccontextmanager
async def running(counter: Counter) -> AsyncIterator[FoxgloveBridge]:
    schema = json.dumps({"type": "object", "properties": {"n": {"type": "integer"}}})
    bridge = FoxgloveBridge(counter.poll, channels=[Channel(1, "/count", "Count", schema)], host="127.0.0.1",
                            port=0, policy=AccessPolicy(bind_host="127.0.0.1"), rate_hz=RATE_HZ)
    await asyncio.to_thread(bridge.start)
    try:
        yield bridge
    finally:
        await asyncio.to_thread(bridge.stop)


async def connect(bridge: FoxgloveBridge, **kw: Any) -> ClientConnection:
    ws = await websockets.connect(f"ws://127.0.0.1:{bridge.port}", subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                                  open_timeout=30, **kw)
    assert json.loads(await ws.recv())["op"] == "serverInfo"
    assert json.loads(await ws.recv())["op"] == "advertise"
    return ws


async def subscribe(ws: ClientConnection, sub_id: int, channel_id: int = 1) -> None:
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": channel_id}]}))


async def next_text(ws: ClientConnection) -> dict[str, Any]:
    while True:
        msg = await asyncio.wait_for(ws.recv(), 30)
        if isinstance(msg, str):
            parsed: dict[str, Any] = json.loads(msg)
            return parsed


async def wait_until(check: Any, what: str, timeout_s: float = 60.0) -> None:
    for _ in range(int(timeout_s / 0.05)):
        if check():
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_stalled_client_loses_only_its_own_frames_and_is_cut_off() -> None:
    async def scenario() -> None:
        counter = Counter()
        async with running(counter) as bridge:
            good = await connect(bridge)
            # a client that reads nothing more: a tiny receive buffer, and websockets stops reading
            # from the socket once max_queue frames wait
            raw = socket.socket()
            raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            raw.connect(("127.0.0.1", bridge.port))
            stalled = await connect(bridge, sock=raw, max_queue=1)
            await subscribe(good, 1)
            await subscribe(stalled, 2)
            seen: list[int] = []

            async def read_good() -> None:
                while True:
                    frame = await good.recv()
                    assert isinstance(frame, bytes)
                    _, sub_id, log_time = struct.unpack_from("<BIQ", frame)
                    assert sub_id == 1
                    seen.append(json.loads(frame[13:])["n"])
                    assert log_time == seen[-1]

            reader = asyncio.create_task(read_good())
            await wait_until(lambda: bridge.stats.cut >= 1, "the stalled client to be cut off")
            at_cut = counter.n
            await wait_until(lambda: bool(seen) and seen[-1] >= at_cut, "the good client to get the newest")
            reader.cancel()
            # the stalled client overflowed its queue (the oldest frames went) and was then cut
            assert bridge.stats.dropped >= 1
            assert bridge.stats.cut == 1
            # the good one got every message, in order, the whole time: nothing of its was dropped
            assert seen == list(range(seen[0], seen[-1] + 1))
            await good.close()
            await stalled.close()

    asyncio.run(scenario())


def test_protocol_errors_get_a_status_and_change_nothing() -> None:
    async def scenario() -> None:
        async with running(Counter()) as bridge:
            ws = await connect(bridge)
            await subscribe(ws, 5, channel_id=99)
            status = await next_text(ws)
            assert status["op"] == "status" and status["level"] == 2 and "99" in status["message"]
            await ws.send("{not json")
            assert "not JSON" in (await next_text(ws))["message"]
            await ws.send(json.dumps({"op": "advertise", "channels": []}))  # client publishing
            assert "not supported" in (await next_text(ws))["message"]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": -1, "channelId": 1}]}))
            assert "[0, 4294967295]" in (await next_text(ws))["message"]
            await ws.send(b"\x01binary")
            assert (await next_text(ws))["level"] == 1
            # nothing of that subscribed anything: the first messageData comes after a valid subscribe
            await subscribe(ws, 7)
            frame = await asyncio.wait_for(ws.recv(), 30)
            assert isinstance(frame, bytes) and struct.unpack_from("<BI", frame) == (1, 7)
            await subscribe(ws, 7)
            assert "already in use" in (await next_text(ws))["message"]
            await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [7]}))
            await asyncio.sleep(0.3)  # frames queued before the unsubscribe still arrive: let them
            with contextlib.suppress(TimeoutError):
                for _ in range(QUEUE_FRAMES + 1):
                    await asyncio.wait_for(ws.recv(), 0.05)
            # then none: subscribed, 0.5 s at RATE_HZ would bring 100 frames
            with pytest.raises(TimeoutError):
                await asyncio.wait_for(ws.recv(), 0.5)
            await ws.close()

    asyncio.run(scenario())


def test_a_port_in_use_is_an_error_naming_it() -> None:
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        bridge = FoxgloveBridge(Counter().poll, channels=[], host="127.0.0.1", port=port,
                                policy=AccessPolicy(bind_host="127.0.0.1"), rate_hz=10)
        with pytest.raises(OSError, match=str(port)):
            bridge.start()

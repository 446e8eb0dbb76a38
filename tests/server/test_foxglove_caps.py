"""The Foxglove bridge under the telemetry caps: a client over a cap gets a 429 naming it."""

from __future__ import annotations

import asyncio
import contextlib
import json

import pytest
import websockets
from websockets.exceptions import InvalidStatus

from server.api.origin import AccessPolicy
from server.live.bridge import FoxgloveBridge
from server.live.protocol import Channel
from tests.server.test_foxglove_bridge import SUBPROTOCOL, Counter, connect


async def _refusal(bridge: FoxgloveBridge) -> tuple[int, str]:
    with pytest.raises(InvalidStatus) as refused:
        await websockets.connect(f"ws://127.0.0.1:{bridge.port}", subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                                 open_timeout=30)
    response = refused.value.response
    return response.status_code, response.body.decode()


def _bridge(**caps: float) -> FoxgloveBridge:
    schema = json.dumps({"type": "object"})
    return FoxgloveBridge(Counter().poll, channels=[Channel(1, "/count", "Count", schema)], host="127.0.0.1",
                          port=0, policy=AccessPolicy(bind_host="127.0.0.1"), rate_hz=50.0, **caps)  # type: ignore[arg-type]


@pytest.mark.parametrize(("caps", "named"), [
    ({"max_per_address": 2, "max_clients": 10}, "stream_max_per_credential=2"),
    ({"max_per_address": 10, "max_clients": 2}, "stream_max_total=2"),
    # 2 clients x 50 Hz = 100 msg/s: the summed rate allows two
    ({"max_per_address": 10, "max_clients": 10, "max_total_rate_hz": 100.0}, "stream_max_total_rate_hz=100 at 50 Hz"),
])
def test_a_client_over_a_cap_is_refused_before_the_upgrade(caps: dict[str, float], named: str) -> None:
    async def scenario() -> None:
        bridge = _bridge(**caps)
        await asyncio.to_thread(bridge.start)
        try:
            async with contextlib.AsyncExitStack() as open_:
                for _ in range(2):
                    open_.push_async_callback((await connect(bridge)).close)
                status, body = await _refusal(bridge)
                assert status == 429 and named in body, body
            # the closed clients free their places
            for _ in range(50):
                if not bridge._admitted:
                    break
                await asyncio.sleep(0.05)
            ws = await connect(bridge)
            await ws.close()
        finally:
            await asyncio.to_thread(bridge.stop)

    asyncio.run(scenario())

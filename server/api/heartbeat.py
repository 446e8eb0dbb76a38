"""The API's heartbeat to the loop: proof that the event loop still answers.

The lifespan runs :func:`beat_forever` on the API's event loop; each beat writes the time to the
loop's control block (:meth:`server.rt.engine.Engine.beat`). A realtime run faults (0 V) when the
last beat is older than ``Settings.api_silence_s``: an event loop that cannot run this task for
that long could not pass on an e-stop either (docs/server.md, "When the API is too busy").
"""

from __future__ import annotations

import asyncio

from server.lab import LabService

#: 50 ms between beats: twenty times within the default 1 s limit, so only a real stall trips it
BEAT_PERIOD_S = 0.05


async def beat_forever(lab: LabService) -> None:
    """Beat every ``BEAT_PERIOD_S`` until cancelled (by the lifespan's end)."""
    while True:
        lab.engine.beat()
        await asyncio.sleep(BEAT_PERIOD_S)

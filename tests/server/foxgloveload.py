"""Does the live Foxglove bridge cost the loop anything? A benchmark, not a test (it prints figures).

One ``flexarm serve`` (Ts from ``--sample-time``, the bridge at ``--rate`` Hz); realtime runs of
``--seconds`` s, first with no Foxglove client, then with ``--readers`` clients reading every
channel and ``--stalled`` clients that subscribe and then read nothing. For each run it prints
the loop's timing of that run (periods, missed deadlines, p99/p99.9/max lateness in µs, from
the run's record), the rows the recorder lost, and what the clients got.

    PYTHONPATH=$PWD python -m tests.server.foxgloveload --sample-time 0.0005 --seconds 10
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import websockets

from tests.server.serverproc import ServerProcess, free_port

SUBPROTOCOL = "foxglove.websocket.v1"


async def _client(uri: str, *, stalled: bool, stop: asyncio.Event, counts: list[int]) -> None:
    kw: dict[str, Any] = {}
    if stalled:  # tiny receive buffer and no reading: its frames pile up on the server
        raw = socket.socket()
        raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        raw.connect(("127.0.0.1", int(uri.rsplit(":", 1)[1])))
        kw = {"sock": raw, "max_queue": 1}
    async with websockets.connect(uri, subprotocols=[SUBPROTOCOL], open_timeout=30, **kw) as ws:  # type: ignore[list-item]
        await ws.recv()
        adv = json.loads(await ws.recv())
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": c["id"], "channelId": c["id"]} for c in adv["channels"]]}))
        if stalled:
            await stop.wait()
            return
        n = 0
        while not stop.is_set():
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            n += isinstance(frame, bytes)
        counts.append(n)


async def _one_run(server: ServerProcess, uri: str, *, seconds: float, readers: int, stalled: int) -> dict[str, Any]:
    stop = asyncio.Event()
    counts: list[int] = []
    tasks = [asyncio.create_task(_client(uri, stalled=False, stop=stop, counts=counts)) for _ in range(readers)]
    tasks += [asyncio.create_task(_client(uri, stalled=True, stop=stop, counts=counts)) for _ in range(stalled)]
    await asyncio.sleep(1.0)  # connected and subscribed
    async with httpx.AsyncClient(base_url=server.url, timeout=30) as http:
        started = (await http.post("/api/run/start", json={"scenario": "paper-exp1", "mode": "realtime",
                                                           "duration_s": seconds})).json()
        run_id = started["run_id"]
        t0 = time.monotonic()
        while True:
            record = (await http.get(f"/api/runs/{run_id}")).json()
            if record.get("status") not in ("running", None):
                break
            await asyncio.sleep(0.5)
        wall = time.monotonic() - t0
    stop.set()
    for task in tasks:  # a stalled client the server cut off ends with a closed connection
        with contextlib.suppress(websockets.ConnectionClosed):
            await task
    return {"record": record, "counts": counts, "wall_s": wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--sample-time", type=float, default=5e-4)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=500.0, help="the bridge's (the stream's) rate, Hz")
    parser.add_argument("--readers", type=int, default=4)
    parser.add_argument("--stalled", type=int, default=4)
    parser.add_argument("--repeat", type=int, default=2, help="pairs of runs (without, with clients), alternating")
    args = parser.parse_args()
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        server = ServerProcess(Path(tmp), FLEXARM_FOXGLOVE_PORT=str(port), FLEXARM_SAMPLE_TIME_S=str(args.sample_time),
                               FLEXARM_STREAM_RATE_HZ=str(args.rate),
                               # all its clients come from this one address: admit them (the caps' defaults: 8)
                               FLEXARM_STREAM_MAX_PER_CREDENTIAL=str(max(8, args.readers + args.stalled)))
        try:
            uri = f"ws://127.0.0.1:{port}"
            for readers, stalled in ((0, 0), (args.readers, args.stalled)) * args.repeat:
                out = asyncio.run(_one_run(server, uri, seconds=args.seconds, readers=readers, stalled=stalled))
                meta = out["record"]
                timing = meta.get("timing") or {}
                print(f"clients: {readers} reading + {stalled} stalled | status {meta.get('status')} | "
                      f"periods {timing.get('periods')} missed {timing.get('missed')} | "
                      f"p99 {timing.get('p99_us')} p99.9 {timing.get('p999_us')} max {timing.get('max_us')} us | "
                      f"rows_lost {meta.get('rows_lost')} | frames per reader {sorted(out['counts'])}",
                      flush=True)
        finally:
            server.close()


if __name__ == "__main__":
    main()

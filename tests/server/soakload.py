"""Load for soak tests and benchmarks: stream clients plus an open-loop request rate, bounded.

:func:`run_load` drives a server on loopback for ``seconds`` and returns what happened:
requests tried, answered 2xx, rejected 4xx (some are invalid on purpose), 5xx, transport
errors, stream messages and stream errors, and the RSS of the given processes at the end of
a warm-up and at the end.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import httpx
import websockets

from tests.server.serverproc import rss_kib

GETS = ("/api/state", "/api/params", "/api/runs", "/api/health", "/api/scenarios", "/api/params/specs")
BAD_PATCH = {"plant": {"tip_mass": -1.0}}  # a negative mass: must be a 422, never a 5xx


@dataclass
class LoadFigures:
    seconds: float = 0.0
    tried: int = 0
    ok: int = 0
    rejected: int = 0  # 4xx
    server_errors: int = 0  # 5xx
    transport_errors: int = 0
    transport_error_kinds: list[str] = field(default_factory=list)  # repr of the first few
    stream_messages: int = 0
    stream_errors: list[str] = field(default_factory=list)
    rss_start_kib: dict[str, int] = field(default_factory=dict)
    rss_end_kib: dict[str, int] = field(default_factory=dict)


def _request_for(k: int) -> tuple[str, str, Any]:
    if k % 10 == 5:
        return "PATCH", "/api/params", BAD_PATCH
    if k % 100 == 50:  # a valid change now and then: it reaches the live run (and its log)
        return "PATCH", "/api/params", {"controller": {"outer_pole": 10.0 + (k // 100) % 2}}
    return "GET", GETS[k % len(GETS)], None


async def _requests(client: httpx.AsyncClient, rate_hz: float, end: float, fig: LoadFigures) -> None:
    pending: set[asyncio.Task[None]] = set()

    async def one(method: str, path: str, body: Any) -> None:
        try:
            response = await client.request(method, path, json=body)
        except httpx.HTTPError as exc:
            fig.transport_errors += 1
            if len(fig.transport_error_kinds) < 5:
                fig.transport_error_kinds.append(f"{method} {path}: {exc!r}")
            return
        code = response.status_code
        if code >= 500:
            fig.server_errors += 1
        elif code >= 400:
            fig.rejected += 1
        else:
            fig.ok += 1

    k, t_next = 0, time.monotonic()
    while t_next < end:  # open loop: a slow answer does not lower the offered rate
        task = asyncio.create_task(one(*_request_for(k)))
        pending.add(task)
        task.add_done_callback(pending.discard)
        fig.tried += 1
        k += 1
        t_next += 1.0 / rate_hz
        await asyncio.sleep(max(0.0, t_next - time.monotonic()))
    if pending:
        await asyncio.wait(pending, timeout=30)


async def _stream(ws_url: str, end: float, fig: LoadFigures) -> None:
    try:
        async with websockets.connect(f"{ws_url}/api/stream", open_timeout=10) as ws:
            while time.monotonic() < end:
                await asyncio.wait_for(ws.recv(), 10)
                fig.stream_messages += 1
    except Exception as exc:  # counted: the soak asserts there are none
        fig.stream_errors.append(repr(exc))


async def _run(url: str, ws_url: str, *, seconds: float, warmup_s: float, stream_clients: int,
               rate_hz: float, pids: dict[str, int]) -> LoadFigures:
    fig = LoadFigures()
    t0 = time.monotonic()
    end = t0 + warmup_s + seconds
    # Idle connections are dropped by the client before uvicorn's 5 s keep-alive timeout closes
    # them: with both at 5 s (the two libraries' defaults) a request can be sent on a connection
    # the server is closing, a client-side race ("server disconnected without a response").
    limits = httpx.Limits(max_connections=64, max_keepalive_connections=32, keepalive_expiry=2.0)
    async with httpx.AsyncClient(base_url=url, timeout=10, limits=limits) as client:
        tasks = [asyncio.create_task(_stream(ws_url, end, fig)) for _ in range(stream_clients)]
        tasks.append(asyncio.create_task(_requests(client, rate_hz, end, fig)))
        await asyncio.sleep(warmup_s)  # the measurement window starts after one-time allocations
        fig.rss_start_kib = {name: rss_kib(pid) for name, pid in pids.items()}
        await asyncio.gather(*tasks)
        fig.rss_end_kib = {name: rss_kib(pid) for name, pid in pids.items()}
    fig.seconds = time.monotonic() - t0
    return fig


def run_load(url: str, ws_url: str, *, seconds: float, warmup_s: float = 3.0, stream_clients: int = 20,
             rate_hz: float = 100.0, pids: dict[str, int] | None = None) -> LoadFigures:
    """Drive the server for ``warmup_s + seconds`` (bounded: it stops by itself)."""
    return asyncio.run(_run(url, ws_url, seconds=seconds, warmup_s=warmup_s, stream_clients=stream_clients,
                            rate_hz=rate_hz, pids=pids or {}))


def table(rows: list[tuple[str, Any]], fmt: Callable[[Any], str] = str) -> str:
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"  {name:<{width}}  {fmt(value)}" for name, value in rows)

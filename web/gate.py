"""A check in front of viser's own HTTP and websocket server, which has no hook for one.

viser 1.1 serves its page and its websocket on one ``websockets.asyncio.server.serve`` and
answers HTTP requests from a ``process_request`` closure made inside
``WebsockServer._background_worker``. :func:`gated_viser_server` builds a
:class:`viser.ViserServer` while ``websockets.asyncio.server.serve`` is wrapped (under a
lock, restored at once) so that viser's ``process_request`` is called only after ``gate``
let the request through: a refused websocket gets its HTTP answer (403) instead of the 101,
so no message is ever read from it. It is pinned to the viser versions in
:data:`SUPPORTED_VISER` and fails closed: if the wrapper was not installed the server is
stopped and an error raised, never served unchecked (tests/web/test_gate.py holds it to that).

``gate`` is any callable; the server's is ``server.dashboard.dashboard_gate`` (Host,
Origin and session checks). web/ never imports server/.
"""

from __future__ import annotations

import http
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import viser
import websockets.asyncio.server as ws_server
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

#: viser releases whose WebsockServer serves through websockets.asyncio.server.serve with a
#: process_request closure (read in viser/infra/_infra.py of each)
SUPPORTED_VISER = ("1.1.",)
_VISER_CLOSURE = "WebsockServer._background_worker.<locals>."
_PATCH_LOCK = threading.Lock()


@dataclass(frozen=True)
class HandshakeRequest:
    """What a gate sees: ``path`` without the query, ``query``, lower-case header names
    mapped to every value, and whether it asks for a websocket."""

    path: str
    query: str
    headers: Mapping[str, Sequence[str]]
    websocket: bool


@dataclass(frozen=True)
class GateAnswer:
    """The HTTP answer that replaces the request (status, extra headers, body)."""

    status: int
    body: bytes = b""
    content_type: str = "text/html; charset=utf-8"
    headers: tuple[tuple[str, str], ...] = ()


HandshakeGate = Callable[[HandshakeRequest], GateAnswer | None]


def handshake_request(request: Request) -> HandshakeRequest:
    """A websockets :class:`Request` as the gate sees it."""
    headers: dict[str, list[str]] = {}
    for name, value in request.headers.raw_items():
        headers.setdefault(name.lower(), []).append(value)
    path, _, query = request.path.partition("?")
    upgrade = ",".join(headers.get("upgrade", [])).lower()
    return HandshakeRequest(path=path, query=query, headers=headers, websocket="websocket" in upgrade)


def _response(answer: GateAnswer) -> Response:
    headers = Headers([("Content-Type", answer.content_type), ("Content-Length", str(len(answer.body))),
                       ("Connection", "close"), *answer.headers])
    return Response(answer.status, http.HTTPStatus(answer.status).phrase, headers, answer.body)


def _gated(gate: HandshakeGate, inner: Callable[..., Any]) -> Callable[..., Any]:
    def process_request(connection: ws_server.ServerConnection, request: Request) -> Any:
        answer = gate(handshake_request(request))
        if answer is not None:
            return _response(answer)
        return inner(connection, request)

    return process_request


def gated_viser_server(gate: HandshakeGate, *, host: str, port: int, verbose: bool = False) -> viser.ViserServer:
    """``viser.ViserServer(host=host, port=port)`` with ``gate`` before every HTTP request and
    websocket handshake. RuntimeError if this viser cannot be gated (then nothing is served)."""
    if not viser.__version__.startswith(SUPPORTED_VISER):
        raise RuntimeError(f"viser {viser.__version__} is not one web/gate.py was checked against "
                           f"({', '.join(SUPPORTED_VISER)}x); refusing to serve the dashboard without its access check")
    installed: list[bool] = []
    with _PATCH_LOCK:
        original = ws_server.serve

        def serve(*args: Any, **kwargs: Any) -> Any:
            inner = kwargs.get("process_request")
            if inner is not None and _VISER_CLOSURE in getattr(inner, "__qualname__", ""):
                kwargs["process_request"] = _gated(gate, inner)
                installed.append(True)
            return original(*args, **kwargs)

        ws_server.serve = serve  # type: ignore[assignment,misc]
        try:
            # viser binds (and retries the next port) inside this call: its start() waits for it
            server = viser.ViserServer(host=host, port=port, verbose=verbose)
        finally:
            ws_server.serve = original  # type: ignore[misc]
    if not installed:
        server.stop()
        raise RuntimeError("could not put the access check in front of viser's websocket server; "
                           "refusing to serve the dashboard unchecked")
    return server

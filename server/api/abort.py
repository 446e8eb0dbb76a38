"""Lets a websocket handler drop its connection without the closing handshake.

ASGI has no "abort": a graceful close waits, like a blocked send, for a peer
that no longer reads, because the server's transport closes only after
flushing its buffer. This outermost middleware keeps the server's own send
callable (uvicorn's protocol method, before any wrapping) and puts an
``abort()`` for the connection in the scope under :data:`ABORT_KEY`.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

ABORT_KEY = "flexarm.abort"
Scope = MutableMapping[str, Any]
ASGIApp = Callable[[Scope, Callable[[], Awaitable[Any]], Callable[[Any], Awaitable[None]]], Awaitable[None]]


class ConnectionAbort:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] == "websocket":
            transport = getattr(getattr(send, "__self__", None), "transport", None)
            if transport is not None and hasattr(transport, "abort"):
                scope[ABORT_KEY] = transport.abort
        await self.app(scope, receive, send)


def abort(scope: Scope) -> bool:
    """Abort the connection of ``scope`` if the server allows it; True if it did."""
    fn = scope.get(ABORT_KEY)
    if fn is None:
        return False
    fn()
    return True

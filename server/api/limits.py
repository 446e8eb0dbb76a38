"""Request-size limit: a body over :data:`MAX_BODY_BYTES` is a 413 before anything parses it."""

from __future__ import annotations

import json

from starlette.types import ASGIApp, Message, Receive, Scope, Send

#: 1 MiB: the largest legitimate body, 200 experiments with every parameter overridden, is
#: about 200 * 60 keys * 40 bytes = 0.5 MB; anything past 1 MiB is a mistake or an attack.
MAX_BODY_BYTES = 1 << 20


class BodySizeLimit:
    """Pure ASGI middleware. A declared ``Content-Length`` over the limit is refused unread;
    a chunked body is read (buffered up to the limit) and refused as soon as it passes it."""

    def __init__(self, app: ASGIApp, *, max_bytes: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > self.max_bytes:
            await self._refuse(send, f"{declared} bytes")
            return
        if declared is not None:  # within the limit; uvicorn delivers no more than declared
            await self.app(scope, receive, send)
            return
        chunks: list[Message] = []
        size = 0
        while True:
            message = await receive()
            chunks.append(message)
            if message["type"] != "http.request":
                break
            size += len(message.get("body", b""))
            if size > self.max_bytes:
                await self._refuse(send, f"more than {self.max_bytes} bytes")
                return
            if not message.get("more_body", False):
                break

        async def replay() -> Message:
            return chunks.pop(0) if chunks else await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, send: Send, got: str) -> None:
        body = json.dumps({"detail": [{"loc": ["body"], "field": "body", "type": "too_large",
                                       "msg": f"body: request body too large ({got}); "
                                              f"the limit is {self.max_bytes} bytes"}]}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()), (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", []):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None  # uvicorn's parser refuses a malformed one before we see it
    return None

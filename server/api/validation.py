"""422 for a request that does not fit its schema: every error names its field, and echoes
nothing that could not be written back as JSON (a NaN sent as a JSON extension, say)."""

from __future__ import annotations

import json
from typing import Any

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

#: where a location starts that is not part of the field's name
_SOURCES = {"body", "path", "query", "header", "cookie"}


def field_name(loc: tuple[int | str, ...] | list[int | str]) -> str:
    """``("body", "params", "plant")`` -> ``"params.plant"``; ``("body", 0, "seed")`` -> ``"[0].seed"``."""
    parts = list(loc[1:] if loc and loc[0] in _SOURCES else loc)
    text = ""
    for part in parts:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or (str(loc[0]) if loc else "request")


async def validation_error(request: Request, exc: Exception) -> JSONResponse:
    """The handler for :class:`RequestValidationError` (installed by ``create_app``)."""
    assert isinstance(exc, RequestValidationError)
    detail = []
    for error in exc.errors():
        loc = list(error.get("loc", ()))
        if error.get("type") == "json_invalid":  # loc is ("body", char offset), not a field
            loc, at = ["body"], f" at character {loc[-1]}" if len(loc) > 1 else ""
            detail.append({"loc": loc, "field": "body", "type": "json_invalid",
                           "msg": f"body: not valid JSON{at} ({error.get('ctx', {}).get('error', 'decode error')})"})
            continue
        name = field_name(loc)
        detail.append({"loc": [str(p) if not isinstance(p, int) else p for p in loc], "field": name,
                       "msg": f"{name}: {error.get('msg', 'invalid')}", "type": str(error.get("type", ""))})
    return JSONResponse({"detail": detail}, status_code=422)


def first_bad_text(value: Any, loc: tuple[int | str, ...] = ()) -> tuple[tuple[int | str, ...], str] | None:
    """Where a decoded JSON value holds a string that is not Unicode text (a lone UTF-16
    surrogate such as ``"\\ud800"``, which JSON's escapes allow), and that string escaped."""
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return loc, value.encode("utf-8", "backslashreplace").decode("ascii", "backslashreplace")
        return None
    if isinstance(value, dict):
        for key, item in value.items():
            bad_key = first_bad_text(key)
            if bad_key:  # name the key by its escaped spelling
                return (*loc, bad_key[1]), bad_key[1]
            bad = first_bad_text(item, (*loc, key))
            if bad:
                return bad
    elif isinstance(value, list):
        for index, item in enumerate(value):
            bad = first_bad_text(item, (*loc, index))
            if bad:
                return bad
    return None


class TextBodyCheck:
    """Pure ASGI middleware: a body that is not UTF-8, or a JSON body with a string that is not
    Unicode text, is a 422 naming where, before any handler sees it (such a key once came back
    in an error message that could not be encoded: a 500; a non-UTF-8 body was FastAPI's
    undocumented 400). Only bodies with a ``\\u`` escape are decoded as JSON twice."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        chunks: list[Message] = []
        body = b""
        while True:  # BodySizeLimit (outside this one) has bounded the body already
            message = await receive()
            chunks.append(message)
            if message["type"] != "http.request":
                break
            body += message.get("body", b"")
            if not message.get("more_body", False):
                break
        try:
            body.decode("utf-8")
        except UnicodeDecodeError as exc:  # FastAPI's parser would answer an undocumented 400
            await _refuse(send, [], "body", "body_not_utf8",
                          f"body: not UTF-8 text (byte {exc.start}: {body[exc.start:exc.start + 1]!r}); "
                          "a JSON body must be UTF-8 (RFC 8259)")
            return
        bad = None
        if b"\\u" in body or b"\\U" in body:
            try:
                bad = first_bad_text(json.loads(body))
            except ValueError:  # not JSON (or not UTF-8): the route's own parser says so
                bad = None
        if bad is not None:
            where, text = bad
            name = field_name(("body", *where)) if where else "body"
            await _refuse(send, list(where), name, "string_unicode",
                          f"{name}: {text!r} is not Unicode text (a lone UTF-16 surrogate escape); "
                          "every string must be valid Unicode")
            return

        async def replay() -> Message:
            return chunks.pop(0) if chunks else await receive()

        await self.app(scope, replay, send)


async def _refuse(send: Send, where: list[int | str], name: str, kind: str, msg: str) -> None:
    """Answer a 422 in the shape of :func:`validation_error` (one item naming ``name``)."""
    payload = json.dumps({"detail": [{"loc": ["body", *where], "field": name, "type": kind, "msg": msg}]},
                         ensure_ascii=True).encode()
    await send({"type": "http.response.start", "status": 422,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(payload)).encode())]})
    await send({"type": "http.response.body", "body": payload})

"""422 for a request that does not fit its schema: every error names its field, and echoes
nothing that could not be written back as JSON (a NaN sent as a JSON extension, say)."""

from __future__ import annotations

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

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

"""HTTP errors that name the bad field and its allowed range."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from flexarm_core import PARAM_SPECS, ParamError
from server.lab import Lab
from server.rt.engine import EngineError

STATUS_OF_KIND = {"param": 422, "conflict": 409, "unsupported": 409, "unavailable": 503}


def lab_of(request: Request) -> Lab:
    """FastAPI dependency: the server's :class:`~server.lab.Lab` (set by the lifespan)."""
    lab: Lab = request.app.state.lab
    return lab


LabDep = Annotated[Lab, Depends(lab_of)]


def param_error(exc: ParamError, *, where: str = "body") -> HTTPException:
    """422 whose detail names the dotted key, the message and the allowed range."""
    spec = PARAM_SPECS.get(exc.key)
    name = exc.key if exc.key.strip() else repr(exc.key)  # an empty group name still gets a label
    return HTTPException(status_code=422, detail=[{
        "loc": [where, *exc.key.split(".")],
        "field": name,
        "msg": f"{name}: {exc.message}",
        "allowed": spec.describe_range() if spec else None,
        "unit": spec.unit if spec else None,
        "type": "param_error",
    }])


def engine_error(exc: EngineError) -> HTTPException:
    if exc.kind == "param" and exc.key:
        return param_error(ParamError(exc.key, str(exc)))
    return HTTPException(status_code=STATUS_OF_KIND.get(exc.kind, 409), detail=str(exc))


def _template(path: str) -> re.Pattern[str]:
    """``/api/jobs/{job_id}`` -> a pattern matching ``/api/jobs/<one segment>``."""
    return re.compile("".join("[^/]+" if part.startswith("{") else re.escape(part)
                              for part in re.split(r"(\{[^}]+\})", path)) + "$")


async def method_not_allowed(request: Request, exc: Exception) -> Response:
    """The handler of Starlette's HTTPException: a 405 lists in ``Allow`` every method the
    OpenAPI document gives the path (Starlette lists only the first route's, so
    ``/api/jobs/{id}`` said GET and not DELETE); other statuses as FastAPI answers them."""
    assert isinstance(exc, StarletteHTTPException)
    if exc.status_code != 405:
        return await http_exception_handler(request, exc)
    path = request.url.path
    methods = sorted({method.upper() for template, operations in request.app.openapi()["paths"].items()
                      if _template(template).match(path) for method in operations})
    allow = ", ".join(methods) or (exc.headers or {}).get("Allow", "")  # a route outside the document
    return JSONResponse({"detail": f"{request.method} is not allowed at {path}; allowed: {allow}"},
                        status_code=405, headers={"Allow": allow})

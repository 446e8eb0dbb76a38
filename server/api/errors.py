"""HTTP errors that name the bad field and its allowed range."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from flexarm_core import PARAM_SPECS, ParamError
from flexarm_core.config.params import flatten
from server.lab import LabService
from server.rt.engine import EngineError

STATUS_OF_KIND = {"param": 422, "conflict": 409, "unsupported": 409, "unavailable": 503}
#: the 422 item ``type`` of a value outside what its own schema allows (a key, a range, a name)
PARAM_ERROR = "param_error"
#: the 422 item ``type`` of values each inside its own schema whose combination is refused: with
#: each other (feasibility of a whole configuration: flexarm_core.run.feasibility), with the current
#: parameters (a sweep's omega0 band, a key fixed during a run) or a product of fields (a sweep's
#: grid). JSON Schema cannot say these; the OpenAPI document describes them at each operation.
PARAM_COMBINATION = "param_combination"


async def lab_of(request: Request) -> LabService:
    """FastAPI dependency: the server's :class:`~server.lab.LabService` (set by the lifespan); ``async``
    so that resolving it takes no thread from the pool (the e-stop route waits for none)."""
    lab: LabService = request.app.state.lab
    return lab


LabDep = Annotated[LabService, Depends(lab_of)]


def alone_in_range(values: Mapping[str, object]) -> bool:
    """True if every dotted key of ``values`` is known and its value passes its own range check
    (``ParamSpec.parse``, the check ``apply_overrides`` makes first, key by key)."""
    for key, value in values.items():
        spec = PARAM_SPECS.get(key)
        if spec is None:
            return False
        try:
            spec.parse(value)
        except ParamError:
            return False
    return True


def request_values(params: Mapping[str, object] | None, *, duration_s: float | None = None) -> dict[str, object]:
    """The dotted keys a request sets: its nested ``params`` and, if given, its ``duration_s``
    as run.duration (what :func:`refusal` checks one by one)."""
    try:
        values = flatten(params or {})
    except ParamError:  # not an object of groups: the build names that (never a combination)
        return {"": None}
    return values if duration_s is None else {**values, "run.duration": duration_s}


def refusal(exc: ParamError, values: Mapping[str, object], *, where: str = "body") -> HTTPException:
    """:func:`param_error` for a request whose dotted-key ``values`` built a config that ``exc`` refused:
    typed :data:`PARAM_COMBINATION` if each value alone is in range (so what was refused is their
    combination, with each other or with the current parameters), else :data:`PARAM_ERROR`."""
    combination = exc.key in PARAM_SPECS and alone_in_range(values)
    return param_error(exc, where=where, kind=PARAM_COMBINATION if combination else PARAM_ERROR)


def param_error(exc: ParamError, *, where: str = "body", kind: str = PARAM_ERROR) -> HTTPException:
    """422 whose detail names the dotted key, the message and the allowed range; ``kind`` is its ``type``."""
    spec = PARAM_SPECS.get(exc.key)
    name = exc.key if exc.key.strip() else repr(exc.key)  # an empty group name still gets a label
    return HTTPException(status_code=422, detail=[{
        "loc": [where, *exc.key.split(".")],
        "field": name,
        "msg": f"{name}: {exc.message}",
        "allowed": spec.describe_range() if spec else None,
        "unit": spec.unit if spec else None,
        "type": kind,
    }])


def engine_error(exc: EngineError, values: Mapping[str, object] | None = None) -> HTTPException:
    """The HTTP error of the loop's refusal; a refused value is a 422 (:func:`refusal` of ``values``)."""
    if exc.kind == "param" and exc.key:
        return refusal(ParamError(exc.key, str(exc)), values or {})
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

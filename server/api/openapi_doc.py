"""The OpenAPI document as this server really behaves (``app.openapi``; ``/openapi.json``).

FastAPI's generated document is completed where it cannot know the truth:

- **security** as configured: with an operator token, the state-changing operations need
  ``HTTPBearer`` (HTTP bearer) and answer 401 without it; without one (loopback only),
  they need nothing from a script and, from a browser, the ``browserSession`` cookie that
  only the URL printed at start sets. The Host and Origin checks of every request are
  described with the schemes (:mod:`server.api.origin`).
- **every status code** an operation can return: 403 (Host, Origin, browser session) on all,
  413 where a body is read, 422 in this server's shape (each item names its ``field``), and
  the route's own (404, 409, 429, 503: declared at the route from :data:`ERRORS`).
- the **parameter object** generated from ``PARAM_SPECS`` (:mod:`server.api.param_schema`).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from server.api.param_schema import PARAMS_SCHEMA, params_schema
from server.settings import Settings

_MESSAGE = {"$ref": "#/components/schemas/ErrorMessage"}
_FIELDS = {"$ref": "#/components/schemas/FieldErrors"}


def _error(description: str, schema: dict[str, Any] = _MESSAGE) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": schema}}}


#: the errors a route can answer besides the ones every route can; routes pick from here
ERRORS: dict[int, dict[str, Any]] = {
    404: _error("no such run or job (also for an id that would resolve outside the data directory)"),
    409: _error("refused in the current phase (a run in progress, no run in progress, a fault latched, "
                "hardware only); nothing changed"),
    429: _error("too many jobs queued; retry after the Retry-After header's seconds"),
    503: _error("the loop process is not running (POST /api/run/reset restarts it); nothing changed"),
}

#: ``responses=`` of the loop commands
COMMAND_ERRORS: dict[int | str, dict[str, Any]] = {409: ERRORS[409], 503: ERRORS[503]}
#: ``responses=`` of the routes of one run or one job
NOT_FOUND: dict[int | str, dict[str, Any]] = {404: ERRORS[404]}
#: ``responses=`` of the job submissions
QUEUE_FULL: dict[int | str, dict[str, Any]] = {429: ERRORS[429]}

_SCHEMAS: dict[str, dict[str, Any]] = {
    "ErrorMessage": {
        "type": "object", "required": ["detail"], "title": "ErrorMessage",
        "properties": {"detail": {"type": "string", "description": "what was wrong and what to do"}},
    },
    "FieldErrors": {
        "type": "object", "required": ["detail"], "title": "FieldErrors",
        "properties": {"detail": {"type": "array", "items": {
            "type": "object", "required": ["loc", "field", "msg", "type"],
            "properties": {
                "loc": {"type": "array", "items": {"anyOf": [{"type": "string"}, {"type": "integer"}]}},
                "field": {"type": "string", "description": "the field or dotted parameter key"},
                "msg": {"type": "string", "description": "starts with the field; says what is allowed"},
                "type": {"type": "string"},
                "allowed": {"anyOf": [{"type": "string"}, {"type": "null"}], "description": "a parameter's range"},
                "unit": {"anyOf": [{"type": "string"}, {"type": "null"}]},
            },
        }}},
    },
}

_ACCESS = ("Every request must carry a Host header naming this server (localhost, an IP address, the bind "
           "host, this machine's name or FLEXARM_ALLOWED_HOSTS: a guard against DNS rebinding) and, if it has "
           "an Origin header, this server's own origin or one of FLEXARM_ALLOWED_ORIGINS; else 403. ")


def security_schemes(settings: Settings) -> dict[str, dict[str, Any]]:
    schemes: dict[str, dict[str, Any]] = {"browserSession": {
        "type": "apiKey", "in": "cookie", "name": f"flexarm-session-{settings.port or 80}",
        "description": _ACCESS + "A state-changing request sent by a browser (it has Origin or Sec-Fetch-* "
                       "headers) also needs this session cookie, which only the URL printed at start "
                       "(/?token=..., a new secret at every start) sets; scripts that send no Origin "
                       "need no cookie.",
    }}
    if settings.operator_token is not None:
        schemes["HTTPBearer"] = {
            "type": "http", "scheme": "bearer",
            "description": "the operator token (FLEXARM_OPERATOR_TOKEN): 'Authorization: Bearer <token>' on "
                           "every state-changing request; reading needs none. " + _ACCESS,
        }
    return schemes


def complete(document: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """Apply the module docstring's changes to FastAPI's ``document`` (in place; returned)."""
    components = document.setdefault("components", {})
    components.setdefault("schemas", {}).update({**_SCHEMAS, PARAMS_SCHEMA: params_schema()})
    for unused in ("HTTPValidationError", "ValidationError"):
        components["schemas"].pop(unused, None)
    components["securitySchemes"] = security_schemes(settings)
    _integer_bounds(document)
    token = settings.operator_token is not None
    for operations in document.get("paths", {}).values():
        for operation in operations.values():
            responses = operation.setdefault("responses", {})
            changes_state = any("HTTPBearer" in requirement for requirement in operation.get("security", []))
            if changes_state:
                operation["security"] = [{"HTTPBearer": []}] if token else [{}, {"browserSession": []}]
                if token:
                    responses["401"] = _error("the operator token is missing or wrong (WWW-Authenticate: Bearer)")
            else:
                operation.pop("security", None)
            responses["403"] = _error("refused by the access checks: a foreign Host or Origin, a wrong URL "
                                      "token, or a browser without the session (see securitySchemes)")
            if "requestBody" in operation:
                responses["413"] = _error("request body over 1 MiB", _FIELDS)
            if "422" in responses:
                responses["422"] = _error("a field or parameter is invalid: each item names it and what is "
                                          "allowed; nothing changed", _FIELDS)
    return document


def _integer_bounds(node: Any) -> None:
    """FastAPI's OpenAPI model holds every bound as a float (``20000.0``): an integer's bounds
    are written back as integers (exact: the bounds used here are below 2**53)."""
    if isinstance(node, dict):
        if node.get("type") == "integer":
            for bound in ("minimum", "maximum"):
                if isinstance(node.get(bound), float) and node[bound].is_integer():
                    node[bound] = int(node[bound])
        for value in node.values():
            _integer_bounds(value)
    elif isinstance(node, list):
        for value in node:
            _integer_bounds(value)


def install(app: FastAPI, settings: Settings) -> None:
    """Make ``app.openapi()`` (and so ``/openapi.json``) return the completed document, built once."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            document = get_openapi(title=app.title, version=app.version, description=app.description,
                                   routes=app.routes)
            app.openapi_schema = complete(document, settings)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

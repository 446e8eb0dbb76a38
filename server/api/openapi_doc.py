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
- the **refusals no schema can state**: where a body that fits its schema can still be a 422
  (a whole configuration that cannot run, a budget over a sum of products, a sweep's omega0
  band that follows the current parameters), the operation's 422 says which rule, with the
  limits this server was started with, and lists the item ``type`` of those refusals in
  :data:`REFUSALS` (a client, and the schemathesis run of the tests, can tell them from a
  value the schema itself forbids).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from flexarm_core import Config
from flexarm_core.identify.acceptance import omega0_range
from server.api.errors import PARAM_COMBINATION
from server.api.param_schema import PARAMS_SCHEMA, params_schema
from server.jobs.budget import BUDGET_EXCEEDED, MAX_RUNS, SAMPLE_BYTES
from server.settings import Settings

#: the extension of a 422 response listing the item ``type`` s a schema-valid body can still get
REFUSALS = "x-schema-valid-refusals"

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
                "type": {"type": "string", "description": (
                    f"what kind of refusal: pydantic's (missing, too_long, ...) or param_error for a value its "
                    f"schema forbids; {PARAM_COMBINATION} for values each allowed by the schema whose "
                    f"combination is refused; {BUDGET_EXCEEDED} for a job over a budget (with budget, limit, "
                    f"requested, unit)")},
                "budget": {"type": "string", "description": "work or disk (type budget_exceeded)"},
                "limit": {"type": "integer", "description": "the budget's limit, in unit"},
                "requested": {"type": "integer", "description": "what the request needs, in unit"},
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
    for (path, method), (kinds, rules) in _refusals(settings).items():
        response = document["paths"][path][method]["responses"]["422"]
        response["description"] += ". Also for a body its schema allows (no JSON Schema can say these): " + rules
        response[REFUSALS] = list(kinds)
    return document


def _refusals(settings: Settings) -> dict[tuple[str, str], tuple[tuple[str, ...], str]]:
    """Per operation: the 422 item types a schema-valid body can get, and the rules behind them."""
    default = Config().plant
    low, high = omega0_range(stiffness=default.stiffness, length=default.length)

    feasible = (f"{PARAM_COMBINATION} when parameters, each in its range, cannot run together "
                "(flexarm_core.run.feasibility: controller.inner_pole above outer_pole, p Ts <= 1, the inner "
                "controller's pole 4p - B > 0, the guessed and the arm's omega0 below the Nyquist frequency "
                "pi/Ts, the simulated arm's friction sub-step, a stable discrete design); the item names the "
                "parameter to change, the derived quantity and what is allowed")
    work = (f"{BUDGET_EXCEEDED} (budget work) when the runs need more than {settings.job_max_samples:,} samples "
            "in all (each run.duration / run.sample_time + 1; FLEXARM_JOB_MAX_SAMPLES)")
    disk = (f"{BUDGET_EXCEEDED} (budget disk) when they would record more than {settings.job_max_disk_bytes:,} "
            f"bytes ({SAMPLE_BYTES} per sample; FLEXARM_JOB_MAX_DISK_BYTES)")
    both = (PARAM_COMBINATION, BUDGET_EXCEEDED)
    return {
        ("/api/params", "patch"): ((PARAM_COMBINATION,), feasible + " with the other current parameters; "
                                   "during a run, also a key fixed for the run (run.*, trajectory.*, estimator.*, "
                                   "controller.anti_windup, controller.omega0_initial, divergence.window)"),
        ("/api/run/start", "post"): ((PARAM_COMBINATION,), feasible),
        ("/api/run/payload", "post"): ((PARAM_COMBINATION,), feasible + ", here the new tip mass with the "
                                       "current parameters"),
        ("/api/experiments", "post"): (both, f"{feasible} (loc body[i]); {work}; {disk}"),
        ("/api/sweeps", "post"): (both, (
            f"{PARAM_COMBINATION} when a value does not fit the current parameters: each omega0 must lie in the "
            "band the plant.tip_mass range gives at the current plant.stiffness c and plant.length L, "
            "sqrt(c / (m L^2)) for m in that range "
            f"([{low:.3g}, {high:.3g}] rad/s at the defaults; the schema shows the widest "
            "band, over all c, L and run.sample_time), each noise_scale times sensors.torque_noise_std within that "
            "key's range, each resulting configuration feasible (as POST /api/run/start), and a grid's "
            f"product of list lengths and seeds at most {MAX_RUNS:,} runs; " + work.replace("the runs", "the runs "
            "(each as long as the current parameters say)"))),
    }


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

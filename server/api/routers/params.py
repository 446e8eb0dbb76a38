"""GET/PATCH /api/params (nested JSON, keys as the CLI's --set) and GET /api/params/specs."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Query, Response
from pydantic import BaseModel, Field, WithJsonSchema

from flexarm_core import PARAM_SPECS, ParamError
from flexarm_core.config.param_spec import ParamKind
from flexarm_core.config.params import flatten
from server.api.errors import engine_error, refusal
from server.api.openapi_doc import COMMAND_ERRORS
from server.api.param_schema import PARAMS_REF
from server.api.seat_scope import OPERATOR_OR_SEAT, ArmDep
from server.lab import Scope
from server.rt.engine import EngineError

router = APIRouter(prefix="/api/params", tags=["params"])


@router.get("")
def get_params(lab: ArmDep) -> dict[str, Any]:
    """The parameters the next run starts with (and the live run uses), nested by group."""
    return lab.params()


@router.patch("", dependencies=[OPERATOR_OR_SEAT], responses=COMMAND_ERRORS)
def patch_params(
    body: Annotated[dict[str, Any], WithJsonSchema(PARAMS_REF), Body(examples=[{"plant": {"tip_mass": 0.03}}])],
    lab: ArmDep,
    response: Response,
    scope: Annotated[Scope | None, Query(description=(
        "run: the live run only (the default during a run); default: what later runs start "
        "with (the default between runs); both"))] = None,
) -> dict[str, Any]:
    """Change some parameters. During a run they reach the loop at the next sample, are
    logged with their run time, and apply to that run only unless ``scope`` is ``default`` or
    ``both``; between runs they change the defaults. The header ``Flexarm-Applied-To`` says
    where they landed (``run``, ``default`` or both); the body shows those parameters. A bad key
    or value is a 422 naming it and its range; values each in range that cannot be used together
    with the other parameters (the whole configuration's feasibility) or now (a key fixed during
    a run) are a 422 of type ``param_combination``. Nothing changes then."""
    try:
        values = flatten(body)
    except ParamError as exc:
        raise refusal(exc, {}) from None
    try:
        result = lab.patch(body, scope=scope)
        response.headers["Flexarm-Applied-To"] = ",".join(result.applied_to)
        return result.params
    except ParamError as exc:
        raise refusal(exc, values) from None
    except EngineError as exc:
        raise engine_error(exc, values) from None


class ParamSpecOut(BaseModel):
    """One dotted key as GET /api/params/specs gives it (flexarm_core.config.param_spec.ParamSpec)."""

    unit: str
    low: int | float | None = Field(description="lowest value allowed (null: not a number)")
    high: int | float | None = Field(description="highest value allowed (null: not a number)")
    kind: ParamKind
    doc: str = Field(description="one line: what the key means (the CLI's --set help)")
    detail: str = Field(description="why the default and what was measured (docs/parameters.md); '' if none")
    choices: list[str]
    optional: bool = Field(description="'none' turns the feature off")
    range: str = Field(description="the allowed values as an error message names them")


@router.get("/specs")
def specs() -> dict[str, ParamSpecOut]:
    """Unit, range, kind, meaning and rationale of every dotted key."""
    return {key: ParamSpecOut(unit=s.unit, low=s.low, high=s.high, kind=s.kind, doc=s.doc, detail=s.detail,
                              choices=list(s.choices), optional=s.optional, range=s.describe_range())
            for key, s in PARAM_SPECS.items()}

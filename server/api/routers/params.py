"""GET/PATCH /api/params (nested JSON, keys as the CLI's --set) and GET /api/params/specs."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body

from flexarm_core import PARAM_SPECS, ParamError
from server.api.auth import OPERATOR
from server.api.errors import LabDep, engine_error, param_error
from server.rt.engine import EngineError

router = APIRouter(prefix="/api/params", tags=["params"])


@router.get("")
def get_params(lab: LabDep) -> dict[str, Any]:
    """The parameters the next run starts with (and the live run uses), nested by group."""
    return lab.params()


@router.patch("", dependencies=[OPERATOR])
def patch_params(
    body: Annotated[dict[str, Any], Body(examples=[{"plant": {"tip_mass": 0.03}}])],
    lab: LabDep,
) -> dict[str, Any]:
    """Change some parameters; during a run they also reach the loop at the next sample and
    are logged with their run time. A bad key or value is a 422 naming it and its range;
    nothing changes then."""
    try:
        return lab.patch_params(body)
    except ParamError as exc:
        raise param_error(exc) from None
    except EngineError as exc:
        raise engine_error(exc) from None


@router.get("/specs")
def specs() -> dict[str, Any]:
    """Unit, range, kind and meaning of every dotted key."""
    return {key: {"unit": s.unit, "low": s.low, "high": s.high, "kind": s.kind, "doc": s.doc,
                  "choices": list(s.choices), "optional": s.optional, "range": s.describe_range()}
            for key, s in PARAM_SPECS.items()}

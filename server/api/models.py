"""Request bodies. Parameter values are checked against flexarm_core.PARAM_SPECS by the Lab,
so a range lives in one place; these models only fix the shape. Every request model refuses
keys it does not know (``{"senario": ...}`` is a 422, not a run with the defaults)."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import annotated_types
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, WithJsonSchema

from flexarm_core import PARAM_SPECS
from server.api.param_schema import PARAMS_REF, spec_schema

#: checked by flexarm_core (ranges, feasibility); the schema shows every key with its range
NestedParams = Annotated[dict[str, dict[str, Any]], WithJsonSchema(PARAMS_REF)]
#: 2**53 - 1: a seed is kept in run records and read by tools in int64 and in float64 (JSON in
#: JavaScript, MATLAB): this is the largest integer both hold exactly (the OpenAPI document's
#: numbers are floats too, so a larger bound would be shown rounded)
MAX_SEED = 2**53 - 1


class RequestModel(BaseModel):
    """Base of every request body: unknown keys are a 422 naming them."""

    model_config = ConfigDict(extra="forbid")


def _spec_bounds(key: str) -> tuple[float, float]:
    spec = PARAM_SPECS[key]
    assert spec.low is not None and spec.high is not None
    return spec.low, spec.high


# The widest omega0 = sqrt(c / (m L^2)) (eq 5) any configuration allows, from the ranges of
# plant.stiffness, plant.tip_mass and plant.length; a sweep narrows it to its base
# configuration's (flexarm_core.sweep.sweep_config says which range). Bounding each value
# also keeps the width of a random range finite (numpy's uniform overflowed on +-1e308).
_C, _M, _L = _spec_bounds("plant.stiffness"), _spec_bounds("plant.tip_mass"), _spec_bounds("plant.length")
OMEGA0_MIN = math.sqrt(_C[0] / (_M[1] * _L[1] ** 2))
OMEGA0_MAX = math.sqrt(_C[1] / (_M[0] * _L[0] ** 2))
_GUESS = _spec_bounds("controller.omega0_initial")
def _not_bool(value: Any) -> Any:
    # pydantic's lax mode reads true as 1; in JSON Schema a boolean is no number
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got {str(value).lower()}")
    return value


#: a run length, checked as run.duration; the schema shows that key's range
Duration = Annotated[float, BeforeValidator(_not_bool), WithJsonSchema(spec_schema(PARAM_SPECS["run.duration"]))]
#: a tip mass, checked as plant.tip_mass; the schema shows that key's range
TipMass = Annotated[float, BeforeValidator(_not_bool), WithJsonSchema(spec_schema(PARAM_SPECS["plant.tip_mass"]))]


def in_range(low: float, high: float | None, unit: str) -> Any:
    """A finite float in [low, high] (``high`` None: no upper bound); a 422 names the range."""
    def check(value: float) -> float:
        if value < low or (high is not None and value > high):
            shown = f"[{low:.4g}, {high:.4g}]" if high is not None else f">= {low:.4g}"
            raise ValueError(f"{value:g} is outside the allowed range {shown} {unit}".rstrip())
        return value

    bounds: dict[str, Any] = {"minimum": low, **({"maximum": high} if high is not None else {})}  # shown; check checks
    return Annotated[float, Field(allow_inf_nan=False, json_schema_extra=bounds), BeforeValidator(_not_bool),
                     AfterValidator(check)]


def whole(low: int, high: int) -> tuple[Any, ...]:
    """The ``Annotated`` metadata of an integer in [low, high] that is not a boolean."""
    return annotated_types.Ge(low), annotated_types.Le(high), BeforeValidator(_not_bool)


#: a run's seed
Seed = Annotated[int, *whole(0, MAX_SEED)]
#: a boolean that is true or false in the JSON (not 1, "yes")
Flag = StrictBool


#: a sweep's true omega0 values, rad/s
SweepOmega0 = in_range(OMEGA0_MIN, OMEGA0_MAX, "rad/s")
#: a sweep's initial guesses, rad/s: the range of controller.omega0_initial
SweepGuess = in_range(*_GUESS, "rad/s")
#: a sweep's noise factors: >= 0 (the noise itself is checked against sensors.torque_noise_std)
SweepNoise = in_range(0.0, None, "")


class StartRequest(RequestModel):
    """``POST /api/run/start``; every field optional."""

    scenario: str | None = Field(default=None, description="preset from GET /api/scenarios; default: current params")
    params: NestedParams | None = Field(default=None, description='overrides, e.g. {"plant": {"tip_mass": 0.03}}')
    mode: Literal["realtime", "fast"] = Field(default="realtime", description="paced to the wall clock, or ASAP")
    duration_s: Duration | None = Field(default=None, description="run length in s (run.duration)")
    seed: Seed = Field(default=0, description="seed of the simulated arm's sensor noise")


class PayloadRequest(RequestModel):
    """``POST /api/run/payload``: the new tip mass, now."""

    tip_mass_kg: TipMass = Field(..., description="new tip mass in kg (range of plant.tip_mass)")


class ExperimentSpec(RequestModel):
    """One headless run of ``POST /api/experiments``."""

    scenario: str | None = None
    params: NestedParams | None = None
    seed: Seed = Field(default=0)
    duration_s: Duration | None = None


class RunStarted(BaseModel):
    run_id: str
    mode: str

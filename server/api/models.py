"""Request bodies. Parameter values are checked against flexarm_core.PARAM_SPECS by the Lab,
so a range lives in one place; these models only fix the shape. Every request model refuses
keys it does not know (``{"senario": ...}`` is a 422, not a run with the defaults)."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import annotated_types
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, WithJsonSchema

from flexarm_core import PARAM_SPECS, SCENARIOS
from flexarm_core.config.scenarios import DEFAULT_SCENARIO
from flexarm_core.identify.acceptance import omega0_range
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


# The widest band of a sweep's true omega0 any configuration allows: omega0_range (the omega0 the
# plant.tip_mass range gives, eq 5: the sweep's own check, flexarm_core.batch.sweep.sweep_config) at the
# ends of the plant.stiffness and plant.length ranges, its top capped at the Nyquist frequency
# pi/Ts of the shortest run.sample_time (feasibility refuses an arm with omega0 Ts >= pi). The
# schema shows this band (no configuration accepts a value outside it); a sweep is checked
# against its current configuration's band, a 422 of type param_combination naming it.
# Bounding each value also keeps the width of a random range finite (numpy's uniform overflowed
# on +-1e308).
_C, _L = _spec_bounds("plant.stiffness"), _spec_bounds("plant.length")
OMEGA0_MIN = omega0_range(stiffness=_C[0], length=_L[1])[0]
OMEGA0_MAX = min(omega0_range(stiffness=_C[1], length=_L[0])[1], math.pi / _spec_bounds("run.sample_time")[0])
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


#: a scenario's name (GET /api/scenarios lists them); checked by server.configs.build_config
ScenarioName = Annotated[str, WithJsonSchema({"type": "string", "enum": list(SCENARIOS)})]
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

    scenario: ScenarioName | None = Field(default=None,
                                          description="preset from GET /api/scenarios; default: current params"
                                                      f" (at the server's start, {DEFAULT_SCENARIO}'s)")
    params: NestedParams | None = Field(default=None, description='overrides, e.g. {"plant": {"tip_mass": 0.03}}')
    mode: Literal["realtime", "fast"] = Field(default="realtime", description="paced to the wall clock, or ASAP")
    duration_s: Duration | None = Field(default=None, description="run length in s (run.duration)")
    seed: Seed = Field(default=0, description="seed of the simulated arm's sensor noise")
    target: Literal["rig"] | None = Field(
        default=None, description="rig: a seat's run on its class's rig, in its slot of the rig's queue "
                                  "(POST /api/rig/queue); default: the arm the token names")


class PayloadRequest(RequestModel):
    """``POST /api/run/payload``: the new tip mass, now."""

    tip_mass_kg: TipMass = Field(..., description="new tip mass in kg (range of plant.tip_mass)")


class ExperimentSpec(RequestModel):
    """One headless run of ``POST /api/experiments``."""

    scenario: ScenarioName | None = Field(default=None, description="preset from GET /api/scenarios; default: "
                                                                    "the current params")
    params: NestedParams | None = None
    seed: Seed = Field(default=0)
    duration_s: Duration | None = None


class RunStarted(BaseModel):
    run_id: str
    mode: str

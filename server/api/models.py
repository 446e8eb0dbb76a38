"""Request bodies. Parameter values are checked against flexarm_core.PARAM_SPECS by the Lab,
so a range lives in one place; these models only fix the shape."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

NestedParams = dict[str, dict[str, Any]]
#: 2**63 - 1: the seed is kept in run records and must fit an int64 for tools reading them
MAX_SEED = 2**63 - 1


class StartRequest(BaseModel):
    """``POST /api/run/start``; every field optional."""

    scenario: str | None = Field(default=None, description="preset from GET /api/scenarios; default: current params")
    params: NestedParams | None = Field(default=None, description='overrides, e.g. {"plant": {"tip_mass": 0.03}}')
    mode: Literal["realtime", "fast"] = Field(default="realtime", description="paced to the wall clock, or ASAP")
    duration_s: float | None = Field(default=None, description="run length in s (run.duration)")
    seed: int = Field(default=0, ge=0, le=MAX_SEED, description="seed of the simulated arm's sensor noise")


class PayloadRequest(BaseModel):
    """``POST /api/run/payload``: the new tip mass, now."""

    tip_mass_kg: float = Field(..., description="new tip mass in kg (range of plant.tip_mass)")


class ExperimentSpec(BaseModel):
    """One headless run of ``POST /api/experiments``."""

    scenario: str | None = None
    params: NestedParams | None = None
    seed: int = Field(default=0, ge=0, le=MAX_SEED)
    duration_s: float | None = None


class RunStarted(BaseModel):
    run_id: str
    mode: str

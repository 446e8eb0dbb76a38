"""POST /api/sweeps: Monte Carlo sweeps on the vectorised batch engine (the engine of ``flexarm sweep``)."""

from __future__ import annotations

import asyncio
import dataclasses
import functools
from typing import Any, Literal

from fastapi import APIRouter, Request
from pydantic import Field

from flexarm_core import PARAM_SPECS, ParamError
from flexarm_core.params import PayloadParams
from flexarm_core.sweep import SWEEP_FIELDS, grid_points, random_points, run_sweep, summarize_sweep
from server.api.auth import OPERATOR
from server.api.errors import LabDep, param_error
from server.api.models import RequestModel, SweepGuess, SweepNoise, SweepOmega0
from server.jsonsafe import json_safe

router = APIRouter(prefix="/api", tags=["experiments"], dependencies=[OPERATOR])
MAX_RUNS = 20_000  # ~20 s on this 2-core machine (bench/RESULTS.md: ~1,000 runs/s)
Method = Literal["algebraic", "svf-ls"]


class SweepRequest(RequestModel):
    """A grid (lists) or, with ``random``, that many runs sampled uniformly from [min, max] of each list."""

    omega0: list[SweepOmega0] = Field(default=[15.2], min_length=1, description="true omega0 values [rad/s]")
    omega0_initial: list[SweepGuess] = Field(default=[9.0], min_length=1, description="initial guesses [rad/s]")
    noise_scale: list[SweepNoise] = Field(default=[1.0], min_length=1, description="x the default torque noise")
    methods: list[Method] = Field(default=["algebraic"], min_length=1)
    seeds: int = Field(default=10, ge=1, le=MAX_RUNS, description="seeds per grid point (grid) / first seed offset")
    random: int | None = Field(default=None, ge=1, le=MAX_RUNS, description="sample this many runs at random")
    rows: bool = Field(default=True, description="return one row per run (else only the summary)")


@router.post("/sweeps")
async def sweeps(body: SweepRequest, request: Request, lab: LabDep) -> dict[str, Any]:
    """Run the sweep headless on the worker pool; returns ``{"fields", "rows", "summary"}``.

    Rows have the ``flexarm sweep`` CSV columns. Every run has automatic
    re-identification off (the batch engine has no residual monitor), so a row
    is reproduced exactly by ``flexarm simulate`` with the same settings and seed.
    """
    if body.random is not None:
        points = random_points(
            body.random, omega0=(min(body.omega0), max(body.omega0)),
            omega0_initial=(min(body.omega0_initial), max(body.omega0_initial)),
            noise_scale=(min(body.noise_scale), max(body.noise_scale)), methods=list(body.methods),
        )  # fmt: skip
    else:
        n = len(body.omega0) * len(body.omega0_initial) * len(body.noise_scale) * len(body.methods) * body.seeds
        if n > MAX_RUNS:
            raise param_error(ParamError("body", f"the grid has {n} runs; at most {MAX_RUNS} per request"))
        points = grid_points(body.omega0, body.omega0_initial, body.noise_scale, body.methods, range(body.seeds))
    spec = PARAM_SPECS["controller.omega0_initial"]
    for p in points:  # the sweep checks omega0 and noise itself; the guess has the controller's range
        try:
            spec.parse(p.omega0_initial)
        except ParamError as exc:
            raise param_error(exc, where="body.omega0_initial") from None
    base = dataclasses.replace(lab.config, payload=PayloadParams())  # the batch engine has no payload change
    run = functools.partial(run_sweep, points, base=base, executor=request.app.state.experiment_pool)
    try:
        result = await asyncio.get_running_loop().run_in_executor(None, run)
    except ParamError as exc:
        raise param_error(exc, where="body") from None
    return json_safe(
        {"fields": list(SWEEP_FIELDS), "rows": result.rows() if body.rows else [], "summary": summarize_sweep(result)}
    )

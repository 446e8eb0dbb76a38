"""POST /api/experiments: a batch of headless fast runs in worker processes."""

from __future__ import annotations

import asyncio
import functools
from typing import Any

from fastapi import APIRouter, Request

from flexarm_core import ParamError
from server.api.auth import OPERATOR
from server.api.errors import LabDep, param_error
from server.api.models import ExperimentSpec
from server.configs import build_config
from server.experiments import run_experiment
from server.jsonsafe import json_safe

router = APIRouter(prefix="/api", tags=["experiments"], dependencies=[OPERATOR])
MAX_EXPERIMENTS = 200


@router.post("/experiments")
async def experiments(specs: list[ExperimentSpec], request: Request,
                      lab: LabDep) -> list[dict[str, Any]]:
    """Run each {scenario, params, seed, duration_s} headless (fast mode, simulated arm) and
    return their summaries in order, each with the id of its run record. All are validated
    before any runs: a bad one is a 422 naming its index and field."""
    if len(specs) > MAX_EXPERIMENTS:
        raise param_error(ParamError("body", f"at most {MAX_EXPERIMENTS} experiments per request, got {len(specs)}"))
    configs = []
    for i, spec in enumerate(specs):
        try:
            configs.append(build_config(lab.config, scenario=spec.scenario, params=spec.params,
                                        duration_s=spec.duration_s))
        except ParamError as exc:
            raise param_error(exc, where=f"body[{i}]") from None
    pool = request.app.state.experiment_pool
    loop = asyncio.get_running_loop()
    jobs = [loop.run_in_executor(pool, functools.partial(
        run_experiment, str(lab.store.data_dir), config, scenario=spec.scenario, seed=spec.seed))
        for spec, config in zip(specs, configs, strict=True)]
    return [json_safe(r) for r in await asyncio.gather(*jobs)]

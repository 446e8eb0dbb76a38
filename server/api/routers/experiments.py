"""POST /api/experiments: a batch of headless fast runs, as a job (GET /api/jobs/{id})."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Request
from fastapi.responses import Response
from pydantic import Field

from flexarm_core import ParamError
from server.api.auth import OPERATOR
from server.api.errors import LabDep, refusal, request_values
from server.api.links import JOB_ACCEPTED_LINKS
from server.api.models import ExperimentSpec
from server.api.openapi_doc import QUEUE_FULL
from server.api.routers.jobs import accepted, budget_refused, jobs_of, queue_full
from server.configs import build_config
from server.jobs.budget import BudgetError, check_experiments
from server.jobs.manager import JobQueueFullError
from server.records.store import new_run_id

router = APIRouter(prefix="/api", tags=["experiments"], dependencies=[OPERATOR])
MAX_EXPERIMENTS = 200


@router.post("/experiments", status_code=202,
              responses={202: {"description": "the job, queued", "links": JOB_ACCEPTED_LINKS}, **QUEUE_FULL})
def experiments(specs: Annotated[list[ExperimentSpec], Field(min_length=1, max_length=MAX_EXPERIMENTS)],
                request: Request, lab: LabDep) -> Response:
    """Run each {scenario, params, seed, duration_s} headless (fast mode, simulated arm) as one job:
    202 with the job (``Location: /api/jobs/{id}``); its result is the list of summaries in order,
    each with the id of its run record. All are validated, and the job checked against the work
    budget (samples) and the disk budget (bytes recorded), before anything runs: a bad spec is a
    422 naming its index and field, a job over a budget a 422 naming the budget and its limit.

    What the schema cannot say (a 422 even for a body it allows): a spec whose parameters, each in
    range, do not run together (type ``param_combination``, as for POST /api/run/start), and the
    budgets, which bound a sum of products (type ``budget_exceeded``)."""
    configs = []
    for i, spec in enumerate(specs):
        try:
            configs.append(build_config(lab.config, scenario=spec.scenario, params=spec.params,
                                        duration_s=spec.duration_s))
        except ParamError as exc:
            raise refusal(exc, request_values(spec.params, duration_s=spec.duration_s), where=f"body[{i}]") from None
    try:
        check_experiments(configs, max_samples=lab.settings.job_max_samples,
                          max_disk_bytes=lab.settings.job_max_disk_bytes)
    except BudgetError as exc:
        raise budget_refused(exc) from None
    run_ids: list[str] = []
    while len(run_ids) < len(configs):  # 3 random bytes per second: make sure 200 differ
        run_id = new_run_id()
        if run_id not in run_ids:
            run_ids.append(run_id)
    manager = jobs_of(request)
    # a spec with no scenario that runs the defaults as they are is recorded under their scenario's name
    runs = [(run_id, config, spec.scenario or lab.param_store.preset_of(config), spec.seed)
            for run_id, config, spec in zip(run_ids, configs, specs, strict=True)]
    try:
        job = manager.submit("experiments", {"data_dir": str(lab.store.data_dir), "runs": runs},
                             total=len(runs), run_ids=run_ids)
    except JobQueueFullError as exc:
        raise queue_full(exc) from None
    return accepted(job)

"""POST /api/sweeps: Monte Carlo sweeps on the vectorised batch engine (that of ``flexarm sweep``), as jobs."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Request
from fastapi.responses import Response
from pydantic import Field

from flexarm_core import PARAM_SPECS, Config, ParamError
from flexarm_core.batch.sweep import SweepPoint, grid_points, random_points, sweep_config
from server.api.auth import OPERATOR
from server.api.errors import PARAM_COMBINATION, LabDep, param_error
from server.api.links import JOB_ACCEPTED_LINKS
from server.api.models import Flag, RequestModel, SweepGuess, SweepNoise, SweepOmega0, whole
from server.api.openapi_doc import QUEUE_FULL
from server.api.routers.jobs import accepted, budget_refused, jobs_of, queue_full
from server.jobs.budget import MAX_RUNS, BudgetError, check_sweep
from server.jobs.manager import JobQueueFullError

router = APIRouter(prefix="/api", tags=["experiments"], dependencies=[OPERATOR])
RunCount = Annotated[int, *whole(1, MAX_RUNS)]
Method = Literal["algebraic", "svf-ls"]


class SweepRequest(RequestModel):
    """A grid (lists) or, with ``random``, that many runs sampled uniformly from [min, max] of each list."""

    omega0: list[SweepOmega0] = Field(default=[15.2], min_length=1, description="true omega0 values [rad/s]")
    omega0_initial: list[SweepGuess] = Field(default=[9.0], min_length=1, description="initial guesses [rad/s]")
    noise_scale: list[SweepNoise] = Field(default=[1.0], min_length=1, description="x the default torque noise")
    methods: list[Method] = Field(default=["algebraic"], min_length=1)
    seeds: RunCount = Field(default=10, description="seeds per grid point (grid) / first seed offset")
    random: RunCount | None = Field(default=None, description="sample this many runs at random")
    rows: Flag = Field(default=True, description="return one row per run (else only the summary)")


def _points(body: SweepRequest, base: Config) -> list[SweepPoint]:
    """The runs of ``body``, after checking every value they can take (ParamError names it).

    Every field has passed its schema, so what is refused here is a combination: a grid whose
    product of list lengths and seeds is over :data:`MAX_RUNS`, or a value with the current
    parameters (the omega0 band of plant.stiffness and plant.length, the noise against the
    range of sensors.torque_noise_std, the feasibility of each resulting configuration).

    The check runs on the grid of distinct values (for ``random``: the ends of each range,
    which bound every draw) before anything is drawn, so a range like +-1e308 is a 422, not
    an overflow in the draw."""
    if body.random is None:
        n = len(body.omega0) * len(body.omega0_initial) * len(body.noise_scale) * len(body.methods) * body.seeds
        if n > MAX_RUNS:
            raise ParamError("body", f"the grid has {n} runs; at most {MAX_RUNS} per request")

    def ends(values: list[float]) -> list[float]:
        return values if body.random is None else [min(values), max(values)]

    spec = PARAM_SPECS["controller.omega0_initial"]
    for p in grid_points(ends(body.omega0), ends(body.omega0_initial), ends(body.noise_scale), body.methods,
                         range(1)):
        sweep_config(base, p)  # omega0 and noise: the sweep's own checks
        spec.parse(p.omega0_initial)  # the guess has the controller's range
    if body.random is not None:
        return random_points(
            body.random, omega0=(min(body.omega0), max(body.omega0)),
            omega0_initial=(min(body.omega0_initial), max(body.omega0_initial)),
            noise_scale=(min(body.noise_scale), max(body.noise_scale)), methods=list(body.methods),
        )  # fmt: skip
    return grid_points(body.omega0, body.omega0_initial, body.noise_scale, body.methods, range(body.seeds))


@router.post("/sweeps", status_code=202,
             responses={202: {"description": "the job, queued", "links": JOB_ACCEPTED_LINKS}, **QUEUE_FULL})
def sweeps(body: SweepRequest, request: Request, lab: LabDep) -> Response:
    """Run the sweep headless as a job: 202 with the job (``Location: /api/jobs/{id}``); its result
    is ``{"fields", "rows", "summary"}``. Each run is as long as the current parameters say
    (run.duration, run.sample_time); the job must fit the work budget (runs x samples per run),
    else a 422 names the budget and its limit.

    Rows have the ``flexarm sweep`` CSV columns. The batch engine runs the same residual
    monitor, payload change and loss-of-control detector as a single run, so a row is
    reproduced exactly by ``flexarm simulate`` with the same settings and seed.
    """
    base = lab.config
    try:
        points = _points(body, base)
    except ParamError as exc:
        raise param_error(exc, where="body", kind=PARAM_COMBINATION) from None
    try:
        check_sweep(len(points), base, max_samples=lab.settings.job_max_samples)
    except BudgetError as exc:
        raise budget_refused(exc) from None
    try:
        job = jobs_of(request).submit("sweep", {"points": points, "base": base, "rows": body.rows},
                                      total=len(points))
    except JobQueueFullError as exc:
        raise queue_full(exc) from None
    return accepted(job)

"""GET /api/jobs, GET/DELETE /api/jobs/{id}, POST /api/jobs/{id}/cancel: long work started by
POST /api/experiments or /api/sweeps.

A job's body: ``{"id", "kind": "experiments"|"sweep", "state": "queued"|"running"|"done"|
"failed"|"cancelled", "progress": {"done", "total"}, "created", "started", "ended",
"result", "error"}``; ``result`` is what the starting request used to return, once done.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from server.api.auth import OPERATOR
from server.api.openapi_doc import NOT_FOUND
from server.jobs.budget import BudgetError
from server.jobs.manager import Job, JobManager, JobQueueFullError

router = APIRouter(prefix="/api/jobs", tags=["jobs"])
DEFAULT_LIMIT = 100
MAX_LIMIT = 1000


def jobs_of(request: Request) -> JobManager:
    manager: JobManager = request.app.state.jobs
    return manager


def budget_refused(exc: BudgetError) -> HTTPException:
    return HTTPException(422, detail=[exc.detail])


def queue_full(exc: JobQueueFullError) -> HTTPException:
    return HTTPException(429, detail=str(exc), headers={"Retry-After": "10"})


def accepted(job: Job) -> Response:
    """202 with the job's body and where to follow it."""
    return _json(job.body_json(), status_code=202, headers={"Location": f"/api/jobs/{job.id}"})


def _json(text: str, *, status_code: int = 200, headers: dict[str, str] | None = None) -> Response:
    return Response(text, status_code=status_code, headers=headers, media_type="application/json")


def _unknown(job_id: str) -> HTTPException:
    return HTTPException(404, f"no job {job_id!r} (ended jobs are kept for a while); GET /api/jobs lists them")


@router.get("")
def list_jobs(request: Request,
              limit: Annotated[int, Query(ge=1, le=MAX_LIMIT, description="jobs per page")] = DEFAULT_LIMIT,
              offset: Annotated[int, Query(ge=0, description="jobs to skip, newest first")] = 0,
              ) -> dict[str, Any]:
    """``{"jobs": [job, ...], "total", "limit", "offset"}``, newest first; each job without its
    ``result`` (GET /api/jobs/{id} has it), so that a page stays small."""
    total, page = jobs_of(request).page(limit=limit, offset=offset)
    return {"jobs": page, "total": total, "limit": limit, "offset": offset}


@router.get("/{job_id}", response_class=Response,
            responses={200: {"content": {"application/json": {}}}, **NOT_FOUND})
def get_job(job_id: str, request: Request) -> Response:
    """The job's state, progress (runs done of total) and, once done, its result."""
    body = jobs_of(request).get(job_id)
    if body is None:
        raise _unknown(job_id)
    return _json(body)


@router.post("/{job_id}/cancel", dependencies=[OPERATOR], response_class=Response,
             responses={200: {"content": {"application/json": {}}}, **NOT_FOUND})
async def cancel_job(job_id: str, request: Request) -> Response:
    """Cancel: a queued job never starts, a running one's process is killed (its unfinished
    experiment records are removed; finished ones stay). The job stays listed, ``cancelled``;
    an ended job is left as it ended."""
    body = await run_in_threadpool(jobs_of(request).cancel, job_id)
    if body is None:
        raise _unknown(job_id)
    return _json(body)


@router.delete("/{job_id}", dependencies=[OPERATOR], response_class=Response,
               responses={200: {"content": {"application/json": {}}}, **NOT_FOUND})
async def delete_job(job_id: str, request: Request) -> Response:
    """Delete: cancel the job if it is queued or running (as POST /api/jobs/{id}/cancel), then
    forget it, result and all; answers its last body, and a later GET is a 404. The run records
    a done experiments job made stay (DELETE is of the job, not of its runs)."""
    body = await run_in_threadpool(jobs_of(request).delete, job_id)
    if body is None:
        raise _unknown(job_id)
    return _json(body)

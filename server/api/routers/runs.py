"""GET /api/runs, /api/runs/{id}, /api/runs/{id}/data.csv: the recorded runs.

The list is paginated, newest first, and a page reads only its own records' metadata
(order comes from the directory names, which start with the UTC start time). The CSV
streams from the sample file in fixed-size blocks formatted on a worker thread, so a
download costs constant memory and never blocks the event loop.

Ids are checked against the store's pattern (a 422 names ``run_id``), then the run's
directory and the files read are checked to resolve inside the data directory
(:mod:`server.records.paths`), so neither ``..`` nor a symlink serves anything else.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query
from fastapi import Path as PathParam
from fastapi.responses import StreamingResponse

from flexarm_core import COLUMNS
from server.api.openapi_doc import NOT_FOUND
from server.api.seat_scope import ArmDep
from server.lab import LabService
from server.records.csvtext import iter_csv
from server.records.paths import RUN_ID_PATTERN, PathEscapeError, run_path
from server.records.store import SAMPLES, UnknownRunError
from server.seats import SeatLab

router = APIRouter(prefix="/api/runs", tags=["runs"])

RunId = Annotated[str, PathParam(pattern=RUN_ID_PATTERN, description="e.g. 20240131T120000-1a2b3c",
                                 examples=["20240131T120000-1a2b3c"])]
RECORD_FILES = ("metadata.json", "params.json", "param_log.json", "summary.json", "known_omega0.json", SAMPLES)
DEFAULT_LIMIT = 100
MAX_LIMIT = 1000  # ~0.6 MB of metadata per page


def _not_found(run_id: str) -> HTTPException:
    return HTTPException(404, f"no run {run_id!r}; GET /api/runs lists them")


def _inside(lab: LabService | SeatLab, run_id: str, *files: str) -> bool:
    try:
        run_path(lab.store.runs_dir, run_id, *files)
    except PathEscapeError:
        return False
    return True


def _check(lab: LabService | SeatLab, run_id: str, *files: str) -> None:
    if not _inside(lab, run_id, *files):  # same answer as a missing run: do not tell what is out there
        raise _not_found(run_id)


@router.get("")
def list_runs(lab: ArmDep,
              limit: Annotated[int, Query(ge=1, le=MAX_LIMIT, description="runs per page")] = DEFAULT_LIMIT,
              offset: Annotated[int, Query(ge=0, description="runs to skip, newest first")] = 0,
              ) -> dict[str, Any]:
    """``{"runs": [metadata, ...], "total", "limit", "offset"}``: newest first, also runs of earlier
    server processes. The next page is at ``offset + limit`` while that is below ``total``."""
    ids = lab.store.ids()
    page = [lab.store.metadata(run_id) for run_id in ids[offset:offset + limit]
            if _inside(lab, run_id, "metadata.json", SAMPLES)]
    return {"runs": [meta for meta in page if meta is not None], "total": len(ids),
            "limit": limit, "offset": offset}


@router.get("/{run_id}", responses=NOT_FOUND)
def get_run(run_id: RunId, lab: ArmDep) -> dict[str, Any]:
    """Metadata, the ``flexarm simulate --json`` summary (None while running), timing figures,
    the start parameters, the parameter-change log and ``known_omega0``: a simulated run's
    tip-error ratio to a loop that knew omega0 (simulation only), computed after the run ends
    (``{"status": "computing"}`` meanwhile; None on hardware). The summary is final once the
    status is; ``known_omega0`` arrives beside it and never changes it."""
    _check(lab, run_id, *RECORD_FILES)
    try:
        record = lab.store.get(run_id)
    except UnknownRunError:
        raise _not_found(run_id) from None
    if record["known_omega0"] is None and (pending := lab.known_ratios.latest(run_id)) is not None:
        record["known_omega0"] = pending.model_dump()  # computing (or done, the file being written)
    return record


@router.get("/{run_id}/data.csv", response_class=StreamingResponse,
            responses={200: {"content": {"text/csv": {}}}, **NOT_FOUND})
def get_data(run_id: RunId, lab: ArmDep) -> StreamingResponse:
    """The sampled data with a header of flexarm_core.run.record.COLUMNS; values as ``%.17g``, which
    parses back to the recorded float64 exactly. A live run gives the rows recorded so far."""
    _check(lab, run_id, "metadata.json", SAMPLES)
    try:
        path = lab.store.samples_path(run_id)
    except UnknownRunError:
        raise _not_found(run_id) from None
    # a sync iterator: Starlette advances it on its thread pool, one block per step
    return StreamingResponse(iter_csv(path, columns=COLUMNS), media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="{run_id}.csv"'})

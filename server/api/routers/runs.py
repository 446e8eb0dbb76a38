"""GET /api/runs, /api/runs/{id}, /api/runs/{id}/data.csv: the recorded runs.

Ids are checked against the store's pattern (a 422 names ``run_id``), then the run's
directory and the files read are checked to resolve inside the data directory
(:mod:`server.records.paths`), so neither ``..`` nor a symlink serves anything else.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException
from fastapi import Path as PathParam
from fastapi.responses import PlainTextResponse

from server.api.errors import LabDep
from server.lab import Lab
from server.records.paths import RUN_ID_PATTERN, PathEscapeError, run_path
from server.records.store import SAMPLES, UnknownRunError

router = APIRouter(prefix="/api/runs", tags=["runs"])

RunId = Annotated[str, PathParam(pattern=RUN_ID_PATTERN, description="e.g. 20240131T120000-1a2b3c",
                                 examples=["20240131T120000-1a2b3c"])]
RECORD_FILES = ("metadata.json", "params.json", "param_log.json", "summary.json", SAMPLES)


def _not_found(run_id: str) -> HTTPException:
    return HTTPException(404, f"no run {run_id!r}; GET /api/runs lists them")


def _inside(lab: Lab, run_id: str, *files: str) -> bool:
    try:
        run_path(lab.store.runs_dir, run_id, *files)
    except PathEscapeError:
        return False
    return True


def _check(lab: Lab, run_id: str, *files: str) -> None:
    if not _inside(lab, run_id, *files):  # same answer as a missing run: do not tell what is out there
        raise _not_found(run_id)


@router.get("")
def list_runs(lab: LabDep) -> list[dict[str, Any]]:
    """Metadata of every recorded run, oldest first (also those of earlier server processes)."""
    return [meta for meta in lab.store.list() if _inside(lab, str(meta.get("id", "")), "metadata.json", SAMPLES)]


@router.get("/{run_id}")
def get_run(run_id: RunId, lab: LabDep) -> dict[str, Any]:
    """Metadata, the ``flexarm simulate --json`` summary (None while running), timing figures,
    the start parameters and the parameter-change log."""
    _check(lab, run_id, *RECORD_FILES)
    try:
        return lab.store.get(run_id)
    except UnknownRunError:
        raise _not_found(run_id) from None


@router.get("/{run_id}/data.csv", response_class=PlainTextResponse)
def get_data(run_id: RunId, lab: LabDep) -> PlainTextResponse:
    """The sampled data, columns as the CLI's CSV (flexarm_core.record.COLUMNS)."""
    _check(lab, run_id, "metadata.json", SAMPLES)
    try:
        text = lab.store.csv(run_id)
    except UnknownRunError:
        raise _not_found(run_id) from None
    return PlainTextResponse(text, media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="{run_id}.csv"'})

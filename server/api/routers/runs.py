"""GET /api/runs, /api/runs/{id}, /api/runs/{id}/data.csv: the recorded runs."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException
from fastapi.responses import PlainTextResponse

from server.api.errors import LabDep
from server.records.store import UnknownRunError

router = APIRouter(prefix="/api/runs", tags=["runs"])


@router.get("")
def list_runs(lab: LabDep) -> list[dict[str, Any]]:
    """Metadata of every recorded run, oldest first (also those of earlier server processes)."""
    return lab.store.list()


@router.get("/{run_id}")
def get_run(run_id: str, lab: LabDep) -> dict[str, Any]:
    """Metadata, the ``flexarm simulate --json`` summary (None while running), timing figures,
    the start parameters and the parameter-change log."""
    try:
        return lab.store.get(run_id)
    except UnknownRunError:
        raise HTTPException(404, f"no run {run_id!r}; GET /api/runs lists them") from None


@router.get("/{run_id}/data.csv", response_class=PlainTextResponse)
def get_data(run_id: str, lab: LabDep) -> PlainTextResponse:
    """The sampled data, columns as the CLI's CSV (flexarm_core.record.COLUMNS)."""
    try:
        text = lab.store.csv(run_id)
    except UnknownRunError:
        raise HTTPException(404, f"no run {run_id!r}; GET /api/runs lists them") from None
    return PlainTextResponse(text, media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="{run_id}.csv"'})

"""GET /api/runs/{id}/data.mcap and /data.mat: a recorded run in Foxglove's and MATLAB's formats.

The run id and the files read are checked exactly as for the other record routes (the
``RunId`` pattern, then :func:`server.records.paths.run_path`: resolved inside the runs
directory, symlinks followed). The file is written to a temp file in a worker thread
(the event loop never waits on it), streamed, and deleted once sent (or if sending fails).
A live run is exported as far as it was recorded when the request came.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

from server.api.download import written_file
from server.api.routers.runs import RunId
from server.api.seat_scope import ArmDep
from server.records.export_mat import export_mat
from server.records.export_mcap import export_mcap
from server.records.paths import PathEscapeError, run_path
from server.records.store import SAMPLES

router = APIRouter(prefix="/api/runs", tags=["runs"])
_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "no such run"}}


def _directory(lab: ArmDep, run_id: str) -> Path:
    try:
        directory = run_path(lab.store.runs_dir, run_id, "metadata.json", SAMPLES)
    except PathEscapeError:
        directory = None
    if directory is None or not (directory / "metadata.json").is_file():
        # same answer as a missing run: do not tell what is out there
        raise HTTPException(404, f"no run {run_id!r}; GET /api/runs lists them")
    return directory


async def _export(directory: Path, run_id: str, suffix: str, media_type: str,
                  write: Callable[[Path, Path], object]) -> FileResponse:
    return await written_file(lambda tmp: write(directory, tmp), prefix=f"flexarm-{run_id}-",
                              filename=f"{run_id}{suffix}", media_type=media_type)


@router.get("/{run_id}/data.mcap", response_class=FileResponse, responses=_NOT_FOUND)
async def get_mcap(run_id: RunId, lab: ArmDep) -> FileResponse:
    """The run as MCAP: /flexarm/signals (one JSON message per sample), /flexarm/events,
    /flexarm/identifications, with JSON schemas and the run's metadata (docs/records.md)."""
    directory = _directory(lab, run_id)
    return await _export(directory, run_id, ".mcap", "application/octet-stream", export_mcap)


@router.get("/{run_id}/data.mat", response_class=FileResponse, responses=_NOT_FOUND)
async def get_mat(run_id: RunId, lab: ArmDep) -> FileResponse:
    """The run as a MATLAB v5 .mat file: one variable per signal, and the structs summary,
    controller, params, metadata and events (docs/records.md)."""
    directory = _directory(lab, run_id)
    return await _export(directory, run_id, ".mat", "application/x-matlab-data", export_mat)

"""GET /api/state: phase, latest signals, run id and loop timing."""

from __future__ import annotations

from fastapi import APIRouter, Request

from server.api.seat_scope import ArmDep
from server.jobs.placement import describe
from server.lab import LabState
from server.lab.state import Placement

router = APIRouter(prefix="/api", tags=["state"])


@router.get("/state", response_model=LabState, response_model_exclude_unset=True)
def state(lab: ArmDep, request: Request) -> LabState:
    """Phase (idle, running, stopped, fault), the newest sample (s, rad, V, N m, rad/s),
    estimator status, run id, fault reason, and lateness figures in µs of the live run, or of
    the last run frozen at its end (``timing.frozen``), and where the loop and the job processes
    run (``placement``)."""
    placement = Placement.model_validate(describe(lab.engine.pid, request.app.state.jobs))
    return lab.state_model().model_copy(update={"placement": placement})

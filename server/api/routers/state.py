"""GET /api/state: phase, latest signals, run id and loop timing."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.errors import LabDep
from server.lab import LabState

router = APIRouter(prefix="/api", tags=["state"])


@router.get("/state", response_model=LabState, response_model_exclude_unset=True)
def state(lab: LabDep) -> LabState:
    """Phase (idle, running, stopped, fault), the newest sample (s, rad, V, N m, rad/s),
    estimator status, run id, fault reason, and lateness figures in µs of the live run, or of
    the last run frozen at its end (``timing.frozen``)."""
    return lab.state_model()

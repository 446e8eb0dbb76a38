"""GET /api/state: phase, latest signals, run id and loop timing."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.api.errors import LabDep

router = APIRouter(prefix="/api", tags=["state"])


@router.get("/state")
def state(lab: LabDep) -> dict[str, Any]:
    """Phase (idle, running, stopped, fault), the newest sample (s, rad, V, N m, rad/s),
    estimator status, run id, fault reason, and lateness figures in µs."""
    return lab.state()

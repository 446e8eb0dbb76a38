"""GET /api/scenarios: the named presets."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from flexarm_core import SCENARIOS

router = APIRouter(prefix="/api", tags=["scenarios"])


@router.get("/scenarios")
def scenarios() -> list[dict[str, Any]]:
    """Name, description and parameter overrides of each scenario."""
    return [{"name": s.name, "description": s.description, "overrides": s.overrides}
            for s in SCENARIOS.values()]

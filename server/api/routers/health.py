"""GET /api/health: is the API up and the loop process alive."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.api.errors import LabDep

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health")
def health(lab: LabDep) -> dict[str, Any]:
    """``status`` ok while the loop process runs; ``scheduler`` says what it was granted;
    ``loop_died`` why the last loop process died unasked (null while alive)."""
    alive = lab.engine.alive
    return {"status": "ok" if alive else "degraded", "loop_alive": alive, "loop_pid": lab.engine.pid,
            "scheduler": lab.engine.scheduler, "backend": lab.backend_spec.kind,
            "loop_died": None if alive else lab.engine.died_reason, "loop_restarts": lab.engine.restarts}

"""A tiny fake of the server's job API (POST /api/experiments and /api/sweeps answer 202 with a
job, GET/DELETE /api/jobs/{id}, POST /api/jobs/{id}/cancel) as an httpx.MockTransport, for the client's job methods."""

from __future__ import annotations

import json
from typing import Any

import httpx


class FakeJobs:
    """Each job advances one step of ``total`` per GET; ``fail`` makes it end failed."""

    def __init__(self, *, total: int = 3, fail: bool = False) -> None:
        self.total, self.fail = total, fail
        self.jobs: dict[str, dict[str, Any]] = {}
        self.deleted: list[str] = []
        self.cancelled: list[str] = []
        self.submitted: list[tuple[str, Any]] = []
        self.transport = httpx.MockTransport(self.handle)

    def _body(self, kind: str) -> dict[str, Any]:
        job_id = f"job-{len(self.jobs) + 1}"
        body = {"id": job_id, "kind": kind, "state": "queued", "progress": {"done": 0, "total": self.total},
                "created": "2026-01-01T00:00:00Z", "started": None, "ended": None, "result": None, "error": None}
        self.jobs[job_id] = body
        return body

    def handle(self, request: httpx.Request) -> httpx.Response:
        path = request.url.path
        if request.method == "POST" and path in ("/api/experiments", "/api/sweeps"):
            payload = json.loads(request.content)
            if isinstance(payload, list) and any(s.get("seed", 0) < 0 for s in payload):
                return httpx.Response(422, json={"detail": [{"loc": ["body", 0, "seed"], "msg": "seed: must be >= 0"}]})
            kind = "experiments" if path.endswith("experiments") else "sweep"
            self.submitted.append((kind, payload))
            body = self._body(kind)
            return httpx.Response(202, json=body, headers={"Location": f"/api/jobs/{body['id']}"})
        if path.startswith("/api/jobs/"):
            cancel = request.method == "POST" and path.endswith("/cancel")
            job_id = path.removesuffix("/cancel").rsplit("/", 1)[1]
            job = self.jobs.get(job_id)
            if job is None:
                return httpx.Response(404, json={"detail": f"no job {job_id!r}"})
            if cancel or request.method == "DELETE":
                (self.cancelled if cancel else self.deleted).append(job_id)
                job["state"] = "cancelled"
                if not cancel:
                    del self.jobs[job_id]
                return httpx.Response(200, json=job)
            if job["state"] in ("queued", "running"):
                job["state"] = "running"
                job["progress"]["done"] += 1
                if job["progress"]["done"] >= self.total:
                    job["state"] = "failed" if self.fail else "done"
                    job["error"] = "worker died" if self.fail else None
                    job["result"] = None if self.fail else [{"index": i} for i in range(self.total)]
            return httpx.Response(200, json=job)
        if path == "/api/runs":
            offset = int(request.url.params.get("offset", 0))
            runs = [{"id": f"r{i}"} for i in range(5)]
            return httpx.Response(200, json={"runs": runs[offset:offset + 2], "total": 5, "limit": 2,
                                             "offset": offset})
        return httpx.Response(404, json={"detail": "Not Found"})

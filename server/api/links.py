"""OpenAPI links: which value of one response a client passes to which later operation.

A run started by ``POST /api/run/start`` is read back by its ``run_id`` from the record
routes; a job accepted by ``POST /api/experiments`` or ``/api/sweeps`` is followed and
cancelled by its ``id``. Declared here once, as OpenAPI 3 ``links`` on the producing
responses, so that generated clients and schemathesis' stateful mode follow them.
Targets are named by ``operationRef`` (a JSON pointer into this document's ``paths``),
so the links do not depend on the generated operation ids.
"""

from __future__ import annotations

from typing import Any


def operation_ref(path: str, method: str) -> str:
    """``("/api/runs/{run_id}", "get")`` -> ``"#/paths/~1api~1runs~1{run_id}/get"`` (RFC 6901)."""
    return "#/paths/" + path.replace("~", "~0").replace("/", "~1") + "/" + method.lower()


def link(path: str, method: str, description: str, **parameters: str) -> dict[str, Any]:
    """One link object; ``parameters`` maps the target's parameter names to runtime expressions."""
    result: dict[str, Any] = {"operationRef": operation_ref(path, method), "description": description}
    if parameters:
        result["parameters"] = parameters
    return result


_RUN_ID = "$response.body#/run_id"
#: on the 200 of POST /api/run/start: the new run's record, its data, and the commands a live run takes
RUN_STARTED_LINKS: dict[str, Any] = {
    "GetRun": link("/api/runs/{run_id}", "get", "the run's record", run_id=_RUN_ID),
    "GetRunCsv": link("/api/runs/{run_id}/data.csv", "get", "the run's samples as CSV", run_id=_RUN_ID),
    "GetRunMcap": link("/api/runs/{run_id}/data.mcap", "get", "the run as MCAP", run_id=_RUN_ID),
    "GetRunMat": link("/api/runs/{run_id}/data.mat", "get", "the run as a MATLAB .mat file", run_id=_RUN_ID),
    "StopRun": link("/api/run/stop", "post", "end the run"),
    "Reidentify": link("/api/run/reidentify", "post", "restart the run's omega0 identification"),
    "ChangePayload": link("/api/run/payload", "post", "change the run's tip mass"),
    "EmergencyStop": link("/api/run/estop", "post", "emergency stop of the run"),
}

_JOB_ID = "$response.body#/id"
#: on the 202 of POST /api/experiments and /api/sweeps: follow the job, cancel it
JOB_ACCEPTED_LINKS: dict[str, Any] = {
    "GetJob": link("/api/jobs/{job_id}", "get", "the job's state, progress and result", job_id=_JOB_ID),
    "CancelJob": link("/api/jobs/{job_id}/cancel", "post", "cancel the job, which stays listed", job_id=_JOB_ID),
    "DeleteJob": link("/api/jobs/{job_id}", "delete", "cancel the job if live and forget it", job_id=_JOB_ID),
}

#: on the 200 of POST /api/run/estop and /stop: a latched fault or an ended run is cleared by a reset
RESET_LINKS: dict[str, Any] = {
    "Reset": link("/api/run/reset", "post", "back to idle, clearing the fault"),
}

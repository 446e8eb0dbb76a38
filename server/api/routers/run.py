"""POST /api/run/{start,stop,estop,reset,payload,reidentify}: commands to the loop."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fastapi import APIRouter, Request

from flexarm_core import ParamError, apply_overrides
from server.api.errors import engine_error, refusal, request_values
from server.api.links import RESET_LINKS, RUN_STARTED_LINKS
from server.api.models import PayloadRequest, RunStarted, StartRequest
from server.api.openapi_doc import COMMAND_ERRORS
from server.api.seat_scope import OPERATOR_OR_SEAT, ArmDep
from server.lab import LabService
from server.rt.engine import EngineError
from server.seats import SeatLab

router = APIRouter(prefix="/api/run", tags=["run"], dependencies=[OPERATOR_OR_SEAT], responses=COMMAND_ERRORS)


@router.post("/start", response_model=RunStarted,
             responses={200: {"description": "the run started", "links": RUN_STARTED_LINKS}})
def start(lab: ArmDep, request: Request, body: StartRequest | None = None) -> RunStarted:
    """Start a run (defaults: current params, realtime, seed 0); 409 if one is running. With a seat's
    secret and ``"target": "rig"``: the seat's configuration on the class's rig, in its slot only (else a
    409 that says who holds the rig and when the seat's turn comes), its duration cut to the slot's end.

    Each parameter has its range in the schema; a combination that cannot run (the controller's
    discrete design unstable, a pole beyond the sample rate, ...) is a 422 of type
    ``param_combination`` naming the parameters, the derived quantity and what is allowed."""
    body = body or StartRequest.model_validate({})
    values = request_values(body.params, duration_s=body.duration_s)
    desk = getattr(request.app.state, "rig_desk", None)  # the class's rig queue (server.seats.rig_desk)
    try:
        if body.target == "rig" and isinstance(lab, SeatLab):
            if desk is None:
                raise EngineError("this server's class has no rig (flexarm serve --rig-slot)", "unsupported")
            run_id = desk.start_for(lab, scenario=body.scenario, params=body.params, mode=body.mode,
                                    duration_s=body.duration_s, seed=body.seed)
        else:
            if desk is not None and not isinstance(lab, SeatLab):
                desk.refuse_ordinary_start()  # the ordinary arm is the rig: its queue's seats first
            run_id = lab.start_run(scenario=body.scenario, params=body.params, mode=body.mode,
                                   duration_s=body.duration_s, seed=body.seed)
    except ParamError as exc:
        raise refusal(exc, values) from None
    except EngineError as exc:
        raise engine_error(exc, values) from None
    return RunStarted(run_id=run_id, mode=body.mode)


def _command(
    lab: LabService | SeatLab, name: str, values: Mapping[str, object] | None = None, **kw: Any
) -> dict[str, Any]:
    try:
        ack = lab.command(name, **kw)
    except EngineError as exc:
        raise engine_error(exc, values) from None
    return {"ok": True, "t": ack.t, "state": lab.state()}


@router.post("/stop", responses={200: {"description": "the run ended", "links": RESET_LINKS}})
def stop(lab: ArmDep) -> dict[str, Any]:
    """End the run now; it is recorded as stopped."""
    return _command(lab, "stop")


@router.post("/estop", responses={200: {"description": "0 V, phase fault", "links": RESET_LINKS}})
async def estop(lab: ArmDep) -> dict[str, Any]:
    """Emergency stop, accepted in every phase: 0 V at once and phase ``fault`` (latched until a
    reset); a live run is recorded as fault up to here. ``backend_driven`` false and
    ``message`` say when no backend was open (idle, or the loop process is dead): then the
    arm is not driven at all. Never waits behind another request: the request goes to the
    loop through shared memory (no thread pool, no command queue) and the answer comes once
    the loop has written 0 V; ``time_to_zero_s`` is the time from the request to that write,
    ``zero_at`` the loop's monotonic clock [s] at it."""
    try:
        result = await lab.estop_async()
    except EngineError as exc:  # the loop is alive but did not answer within its bound
        raise engine_error(exc) from None
    return {"ok": True, "t": result.t, "backend_driven": result.driven, "message": result.message,
            "time_to_zero_s": result.time_to_zero_s, "zero_at": result.zero_at, "state": lab.state()}


@router.post("/reset")
def reset(lab: ArmDep) -> dict[str, Any]:
    """Back to idle, clearing a fault; restarts the loop process if it died (concurrent resets
    restart it once). 409 during a run: stop it first."""
    return _command(lab, "reset")


@router.post("/payload")
def payload(body: PayloadRequest, lab: ArmDep) -> dict[str, Any]:
    """Change the tip mass (kg) at the next sample; simulated arm only (409 on hardware). A tip mass
    in range that the current parameters cannot run with (the arm's omega0 at or above the Nyquist
    frequency of run.sample_time, ...) is a 422 of type ``param_combination``."""
    values = {"plant.tip_mass": body.tip_mass_kg}
    try:
        apply_overrides(lab.config, values)
    except ParamError as exc:
        raise refusal(exc, values) from None
    return _command(lab, "payload", values, tip_mass_kg=body.tip_mass_kg)


@router.post("/reidentify")
def reidentify(lab: ArmDep) -> dict[str, Any]:
    """Restart the omega0 identification at the next sample."""
    return _command(lab, "reidentify")

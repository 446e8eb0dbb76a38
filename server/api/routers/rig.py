"""The class's rig queue (``flexarm serve --seats N --rig-slot S``): join, see, leave, e-stop, reset.

A seat's secret joins (``POST /api/rig/queue``), sees its place, its estimated wait and, in its slot,
its countdown (``GET /api/rig/queue``; the seat's page polls it every second, which also keeps the
seat in contact), and leaves (``DELETE``). The instructor (operator token) sees the whole queue,
the handovers and the e-stops, and resets the rig after an e-stop (``POST /api/rig/reset``). Any page
that shows the rig presses its e-stop (``POST /api/rig/estop``, a seat's secret or the operator's);
who did is recorded. The seat in its slot starts its run on the rig with ``POST /api/run/start``,
``"target": "rig"`` (server.api.routers.run).
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials
from starlette.concurrency import run_in_threadpool

from flexarm_core import ParamError
from server.api.auth import _bearer
from server.api.errors import engine_error, refusal, request_values
from server.api.models import RunStarted, StartRequest
from server.api.openapi_doc import COMMAND_ERRORS, ERRORS
from server.api.routers.classroom import require_instructor
from server.api.seat_scope import OPERATOR_OR_SEAT, seat_of
from server.rt.engine import EngineError
from server.seats.rig_desk import RigDesk
from server.seats.rig_queue import QueueRefusedError

NO_RIG = ("this server's class has no rig queue: flexarm serve --seats N --rig-address HOST:PORT "
          "--rig-slot SECONDS")
#: every rig route answers 404 on a server without the queue; the commands as the loop's (409, 503)
router = APIRouter(prefix="/api/rig", tags=["rig"], responses={404: {**ERRORS[404], "description": NO_RIG}})


def desk_of(request: Request) -> RigDesk:
    desk: RigDesk | None = getattr(request.app.state, "rig_desk", None)
    if desk is None:
        raise HTTPException(404, NO_RIG)
    return desk


DeskDep = Annotated[RigDesk, Depends(desk_of)]


def _seat_id(request: Request) -> str:
    seat = seat_of(request)
    if seat is None:
        raise HTTPException(403, "the rig's queue is the seats': send the seat's secret as "
                                 "'Authorization: Bearer <secret>'")
    return seat.id


@router.get("/queue")
async def queue(request: Request, desk: DeskDep,
                credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> dict[str, Any]:
    """A seat's secret: ``position`` (0 = it holds the slot, 1 = next; null = not queued), ``wait_s`` (its
    estimated wait), ``slot`` (in its slot: ``ends_in_s``, ``length_s``, ``warnings_s``, ``warning``),
    ``used_s``/``cap_s`` (its rig time), ``holder`` (who holds the rig, until when), ``rig`` (in service or
    why not), and ``run`` (its run on the rig). The operator token: the whole ``queue``, ``handovers`` and
    ``estops`` besides."""
    seat = seat_of(request)
    if seat is None:
        await require_instructor(request, credentials)
    return await run_in_threadpool(desk.status, seat.id if seat is not None else None)


@router.post("/queue", dependencies=[OPERATOR_OR_SEAT], responses={409: ERRORS[409]})
def join(request: Request, desk: DeskDep) -> dict[str, Any]:
    """Join the rig's queue (a seat's secret); joining again keeps the place. 409 once the seat has used
    its rig time for the class (``--rig-cap``)."""
    seat_id = _seat_id(request)
    try:
        desk.queue.join(seat_id)
    except QueueRefusedError as exc:
        raise HTTPException(409, exc.message) from None
    return desk.status(seat_id)


@router.delete("/queue", dependencies=[OPERATOR_OR_SEAT])
def leave(request: Request, desk: DeskDep) -> dict[str, Any]:
    """Leave the queue; a seat that holds the slot gives it up (its run on the rig is stopped, the slot
    passes on after the reset gap)."""
    seat_id = _seat_id(request)
    desk.queue.leave(seat_id)
    return desk.status(seat_id)


@router.post("/run", dependencies=[OPERATOR_OR_SEAT], response_model=RunStarted, responses=COMMAND_ERRORS)
def run_on_rig(request: Request, desk: DeskDep, body: StartRequest | None = None) -> RunStarted:
    """``POST /api/run/start`` with ``"target": "rig"``, for the seat's page: the seat's configuration on the
    rig in its slot (409 outside it, saying who holds the rig and when the seat's turn comes)."""
    seat = seat_of(request)
    if seat is None:
        raise HTTPException(403, "a run on the rig in a slot is a seat's: send the seat's secret")
    body = body or StartRequest.model_validate({})
    try:
        run_id = desk.start_for(seat, scenario=body.scenario, params=body.params, mode=body.mode,
                                duration_s=body.duration_s, seed=body.seed)
    except ParamError as exc:
        raise refusal(exc, request_values(body.params, duration_s=body.duration_s)) from None
    except EngineError as exc:
        raise engine_error(exc) from None
    return RunStarted(run_id=run_id, mode=body.mode)


@router.post("/estop", dependencies=[OPERATOR_OR_SEAT], responses=COMMAND_ERRORS)
async def estop(request: Request, desk: DeskDep) -> dict[str, Any]:
    """The rig's emergency stop, from any seat's page or the instructor's: 0 V at once, phase ``fault``
    latched, the slot ended, the rig out of service until the instructor resets it; recorded with who
    pressed it (``by``)."""
    seat = seat_of(request)
    who = seat.id if seat is not None else "instructor"
    try:
        result = await desk.estop(who)
    except EngineError as exc:
        raise engine_error(exc) from None
    return {"ok": True, "by": who, "t": result.t, "backend_driven": result.driven, "message": result.message,
            "time_to_zero_s": result.time_to_zero_s}


@router.post("/reset", dependencies=[Depends(require_instructor)], responses=COMMAND_ERRORS)
def reset(desk: DeskDep) -> dict[str, Any]:
    """The instructor clears the rig's e-stop (or fault): its health is checked before the next slot."""
    try:
        desk.reset()
    except EngineError as exc:
        raise engine_error(exc) from None
    return desk.status(None)

"""Which arm a request is for: a seat's secret as the Bearer token scopes it to that seat alone.

The seat-aware routes (``/api/run/*``, ``/api/state``, ``/api/runs`` and a run's files,
``/api/params``, ``/api/stream``) take :data:`ArmDep`: the seat's :class:`~server.seats.SeatLab`
when the request carries a seat's secret, else the ordinary :class:`~server.lab.LabService`. Every other
path refuses a seat's secret with 403 (:func:`seats_stay_in_scope`, a dependency of the whole app),
so a seat can neither list the class, nor read the ordinary arm's jobs, nor change the ordinary
arm; a request without a seat's secret never reaches a seat.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials
from starlette.requests import HTTPConnection

from server.api.auth import _bearer, require_operator
from server.lab import LabService
from server.seats import SeatLab

SEAT_ROUTES = "/api/run/*, /api/state, /api/runs, /api/params, /api/stream, /api/lab/*, /api/rig/*"
#: where a seat's secret may go, as the path's segment after /api/: its seat's routes (and the lab's), the server's
#: answers that name no arm (health, scenarios)
SEAT_PATHS = frozenset({"run", "state", "runs", "params", "stream", "lab", "health", "scenarios", "rig"})
#: requests with a seat's secret on these paths keep the seat in contact with the class's rig queue
CONTACT_PATHS = frozenset({"run", "state", "runs", "rig"})


def seat_of(connection: HTTPConnection) -> SeatLab | None:
    """The seat whose secret the request bears (``Authorization: Bearer``), or None."""
    classroom = getattr(connection.app.state, "classroom", None)
    if classroom is None:
        return None
    scheme, _, credentials = connection.headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not credentials.strip():
        return None
    seat: SeatLab | None = classroom.seat_of_token(credentials.strip())
    return seat


def refuse_seat(connection: HTTPConnection) -> None:
    """403 for a seat's secret (on a route that is not a seat's)."""
    if seat_of(connection) is not None:
        raise HTTPException(403, f"a seat's token reaches only its own seat ({SEAT_ROUTES}); this endpoint "
                                 "is not a seat's")


async def seats_stay_in_scope(connection: HTTPConnection) -> None:
    """App-wide dependency: 403 for a seat's secret outside :data:`SEAT_PATHS`."""
    parts = connection.url.path.split("/")
    if not (len(parts) > 2 and parts[1] == "api" and parts[2] in SEAT_PATHS) and seat_of(connection) is not None:
        raise HTTPException(403, f"a seat's token reaches only its own seat ({SEAT_ROUTES}); this endpoint "
                                 "is not a seat's")
    desk = getattr(connection.app.state, "rig_desk", None)
    if desk is not None and len(parts) > 2 and parts[2] in CONTACT_PATHS and (seat := seat_of(connection)):
        desk.queue.seen(seat.id)


async def require_operator_or_seat(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """The operator's rule (:func:`~server.api.auth.require_operator`), or a seat's secret: a seat
    changes its own arm (``async``: the e-stop route waits for no thread)."""
    if seat_of(request) is None:
        await require_operator(request, credentials)


async def arm_of(request: Request) -> LabService | SeatLab:
    """The seat the request's secret names, else the server's ordinary lab."""
    seat = seat_of(request)
    if seat is not None:
        return seat
    lab: LabService = request.app.state.lab
    return lab


OPERATOR_OR_SEAT = Depends(require_operator_or_seat)
ArmDep = Annotated[LabService | SeatLab, Depends(arm_of)]

"""The lab's routes (``docs/lab/README.md``): its questions, and a seat's answers graded against its truth.

``GET /api/lab/questions`` lists the questions with their
units and tolerances; ``POST /api/lab/answers`` (a seat's secret) grades that seat's answers and
stores them (:class:`server.seats.lab.LabBook`). The instructor's table is ``GET /api/class/grades.csv``
(:mod:`server.api.routers.classroom`).
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, ConfigDict
from starlette.concurrency import run_in_threadpool

from server.api.errors import PARAM_ERROR
from server.api.openapi_doc import ERRORS
from server.api.routers.classroom import classroom_of
from server.api.seat_scope import OPERATOR_OR_SEAT, seat_of
from server.seats.lab import BY_ID, QUESTIONS, AnswerError

router = APIRouter(prefix="/api/lab", tags=["lab"])
#: ``responses=`` of the lab's routes on a server without seats
NO_CLASS: dict[int | str, dict[str, Any]] = {
    404: {**ERRORS[404], "description": "this server runs no class (flexarm serve --seats N)"}}


class Answers(BaseModel):
    """``{"answers": {"<question id>": number}}``: each in the question's unit."""

    model_config = ConfigDict(extra="forbid")
    answers: dict[str, Any]


@router.get("/questions", responses=NO_CLASS)
def questions(request: Request) -> dict[str, Any]:
    """``{"questions": [{id, text, unit, tolerance_pct, graded}]}``: the lab's questions, in order (a read
    that names no seat: open, as the other reads are, and to a seat's secret)."""
    classroom_of(request)
    return {"questions": [q.as_dict() for q in QUESTIONS]}


@router.post("/answers", dependencies=[OPERATOR_OR_SEAT], responses=NO_CLASS)
async def answers(body: Answers, request: Request) -> dict[str, Any]:
    """Grade the seat's answers against its hidden truth (now: the payload question against the mass its
    instructor set last) and store them, every attempt kept. ``results``: for each answer whether it is
    within its tolerance (``within_tolerance``; null where it is not graded), never the truth. 422 names
    each unknown id or non-numeric value, and nothing is stored."""
    classroom = classroom_of(request)
    seat = seat_of(request)
    if seat is None:  # the operator (or a server without a token) has no seat to answer for
        raise HTTPException(403, "answers are a seat's: send the seat's secret as 'Authorization: Bearer <secret>'")
    try:
        results = await run_in_threadpool(classroom.lab.submit, seat, body.answers)
    except AnswerError as exc:
        raise HTTPException(422, [{"loc": ["body", "answers"], "msg": problem, "type": PARAM_ERROR,
                                   "allowed": list(BY_ID)} for problem in exc.problems]) from None
    return {"seat": seat.id, "results": results}

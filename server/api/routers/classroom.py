"""The instructor's routes of a class (``/api/class``, operator token only) and a seat's page.

``GET /api/class`` lists every seat with its secret, its state and its truth; the instructor
names a seat, sets its hidden tip mass, resets it, stops every seat at once and downloads every
seat's records in one zip. A seat's secret is refused here (403), as is a server without an
operator token (the listing holds every seat's secret). A seat's ``url`` opens its live view on
the dashboard; ``GET /seat/{id}?token=`` (its ``page_url``) is a plain page: which seat it is and
how to drive it with that secret.
"""

from __future__ import annotations

import csv
import io
import json
from html import escape
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.security import HTTPAuthorizationCredentials
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from flexarm_core import PARAM_SPECS
from server.api.auth import _bearer, require_operator
from server.api.download import written_file
from server.api.errors import engine_error
from server.api.rig_page import rig_panel
from server.api.seat_scope import refuse_seat
from server.rt.engine import EngineError
from server.seats import Classroom, SeatLab
from server.seats.archive import write_archive
from server.seats.lab import QUESTIONS

_MASS = PARAM_SPECS["plant.tip_mass"]


def classroom_of(request: Request) -> Classroom:
    classroom: Classroom | None = getattr(request.app.state, "classroom", None)
    if classroom is None:
        raise HTTPException(404, "this server runs no class: start it with flexarm serve --seats N")
    return classroom


async def require_instructor(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """403 for a seat's secret or a server without an operator token; 401 without the operator's."""
    refuse_seat(request)
    if request.app.state.check_token is None:
        raise HTTPException(403, "the class's listing holds every seat's secret: it needs the operator "
                                 "token (flexarm serve --operator-token, or FLEXARM_OPERATOR_TOKEN)")
    await require_operator(request, credentials)


router = APIRouter(prefix="/api/class", tags=["class"], dependencies=[Depends(require_instructor)])
ClassDep = Annotated[Classroom, Depends(classroom_of)]


class SeatChange(BaseModel):
    """What the instructor changes of a seat: its student's name and its hidden tip mass."""

    student: str | None = Field(default=None, max_length=80, description="the student's name ('' clears it)")
    tip_mass_kg: float | None = Field(default=None, ge=_MASS.low, le=_MASS.high,
                                      description="the seat's hidden tip mass [kg]: the next run starts with it, "
                                                  "a live run changes at the next sample")


def _seat(classroom: Classroom, seat_id: str) -> SeatLab:
    try:
        return classroom.seat(seat_id)
    except KeyError as exc:
        raise HTTPException(404, str(exc.args[0])) from None


@router.get("")
def listing(request: Request, classroom: ClassDep) -> dict[str, Any]:
    """``{"seats": [{id, token, url, student, state, run_id, omega0_estimate, true_omega0 [rad/s],
    tip_mass [kg], tracking_error [rad], missed_periods, lab: {answered, correct, questions}}], "class_seed",
    "loop"}``; ``loop`` is what the seats cost the loop process (mean seat step in µs, periods that ran out
    of time, missed); ``lab`` the seat's answers to the lab (its latest answer to each question); ``url``
    the seat's live view on the dashboard, ``page_url`` its plain page (with the lab's form); ``rig`` (with
    ``--rig-slot``) the class's rig: in service or why not, who holds it, how many wait."""
    out = classroom.listing(str(request.base_url), dashboard_url=_dashboard_url(request))
    desk = getattr(request.app.state, "rig_desk", None)
    if desk is not None:  # the class's rig: in service or why not, who holds it (GET /api/rig/queue has it all)
        rig = desk.status(None)
        out["rig"] = {**rig["rig"], "holder": rig["holder"], "waiting": len(rig["queue"]) - bool(rig["holder"])}
    return out


def _dashboard_url(request: Request) -> str | None:
    """``http://<the host asked>:<dashboard port>/``, or None when no dashboard runs."""
    port = getattr(getattr(request.app.state, "dashboard", None), "port", None)
    if not port:
        return None
    host = request.url.hostname or "127.0.0.1"
    return f"{request.url.scheme}://{f'[{host}]' if ':' in host else host}:{int(port)}/"


@router.patch("/seats/{seat_id}")
def change_seat(seat_id: str, body: SeatChange, request: Request, classroom: ClassDep) -> dict[str, Any]:
    """Name the seat's student and/or set its hidden tip mass."""
    seat = _seat(classroom, seat_id)
    if body.student is not None:
        seat.student = body.student.strip() or None
    if body.tip_mass_kg is not None:
        try:
            seat.set_tip_mass(body.tip_mass_kg)
        except EngineError as exc:
            raise engine_error(exc) from None
    return _one(classroom, request, seat_id)


@router.post("/seats/{seat_id}/reset")
def reset_seat(seat_id: str, request: Request, classroom: ClassDep) -> dict[str, Any]:
    """Stop the seat's run if one is going (recorded as stopped), then back to idle."""
    try:
        classroom.reset_seat(_seat(classroom, seat_id))
    except EngineError as exc:
        raise engine_error(exc) from None
    return _one(classroom, request, seat_id)


@router.post("/stop")
def stop_all(classroom: ClassDep) -> dict[str, Any]:
    """Stop every running seat at once; ``stopped`` names them."""
    try:
        return {"stopped": classroom.stop_all()}
    except EngineError as exc:
        raise engine_error(exc) from None


@router.get("/records.zip", response_class=FileResponse)
async def records(classroom: ClassDep) -> FileResponse:
    """Every seat's records, one .mat per seat (``<seat>_<student>.mat``: its newest run; earlier runs
    under ``earlier/``), each with the seat's truth in ``metadata.truth``; ``index.json`` lists them."""
    return await written_file(lambda tmp: write_archive(classroom, tmp), prefix="flexarm-class-",
                              filename="class-records.zip", media_type="application/zip")


GRADE_COLUMNS = ("seat", "student", "question", "answer", "truth", "verdict", "time")


@router.get("/grades.csv", response_class=Response)
async def grades(classroom: ClassDep) -> Response:
    """Every answer every seat gave, one row each, oldest first per seat: the truth it was graded
    against (at the time it was given), its verdict and its time (UTC, ISO 8601)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(GRADE_COLUMNS)
    for seat in classroom.seats:
        for attempt in await run_in_threadpool(classroom.lab.attempts, seat):
            truth = attempt["truth"]
            writer.writerow([seat.id, seat.student or "", attempt["question"], repr(attempt["answer"]),
                             "" if truth is None else repr(truth), attempt["verdict"], attempt["time"]])
    return Response(out.getvalue(), media_type="text/csv",
                    headers={"content-disposition": 'attachment; filename="class-grades.csv"'})


def _one(classroom: Classroom, request: Request, seat_id: str) -> dict[str, Any]:
    seats: list[dict[str, Any]] = classroom.listing(str(request.base_url),
                                                    dashboard_url=_dashboard_url(request))["seats"]
    return next(s for s in seats if s["id"] == seat_id)


page = APIRouter(tags=["class"])


@page.get("/seat/{seat_id}", response_class=HTMLResponse, include_in_schema=False)
def seat_page(seat_id: str, request: Request, classroom: ClassDep,
              token: Annotated[str, Query(max_length=200)] = "") -> str:
    """The page of a seat's URL; 404 for a wrong secret (whether the seat exists is not told)."""
    seat = classroom.seat_of_token(token)
    if seat is None or seat.id != seat_id:
        raise HTTPException(404, "no seat with that secret here; open the URL your instructor gave you")
    base = str(request.base_url).rstrip("/")
    return (f"<!doctype html><title>flexarm {escape(seat.id)}</title><h1>flexarm: {escape(seat.id)}</h1>"
            f"<p>{escape(seat.student or 'no student named yet')}: this seat is your own simulated arm; "
            "its tip mass is hidden, identify its omega0.</p>"
            f"<pre>from server.client import Lab\nlab = Lab({escape(base)!r}, token={escape(seat.token)!r})\n"
            "run_id = lab.start()\nlab.wait(run_id)\nprint(lab.record(run_id)['summary'])</pre>"
            f"<p>State: <code>curl -H 'Authorization: Bearer {escape(seat.token)}' {escape(base)}/api/state</code></p>"
            + lab_form(base, seat.token)
            + (rig_panel(base, seat.token) if getattr(request.app.state, "rig_desk", None) is not None else ""))


#: the form's script: posts the filled-in answers with the seat's secret, shows each verdict
_LAB_SCRIPT = """<script>
document.getElementById("lab").addEventListener("submit", async (event) => {
  event.preventDefault();
  const answers = {};
  for (const el of event.target.elements) if (el.name && el.value.trim() !== "") answers[el.name] = Number(el.value);
  const out = document.getElementById("verdicts");
  const reply = await fetch(ANSWERS_URL, {method: "POST", body: JSON.stringify({answers}),
    headers: {"Authorization": "Bearer " + SECRET, "content-type": "application/json"}});
  const body = await reply.json();
  out.textContent = reply.ok
    ? body.results.map((r) => `${r.question}: ${r.verdict} (attempt ${r.attempt})`).join("\\n")
    : "refused: " + (Array.isArray(body.detail) ? body.detail.map((d) => d.msg).join("; ") : body.detail);
});
</script>"""


def _js(value: str) -> str:
    """``value`` as a JavaScript string literal that cannot end the script element."""
    return json.dumps(value).replace("<", "\\u003c")


def lab_form(base: str, token: str) -> str:
    """The lab's questions (server.seats.lab) as a form that posts them to ``POST /api/lab/answers``."""
    fields = "".join(
        f"<p><label>{escape(q.text)} [{escape(q.unit)}; within {q.rel_tolerance * 100:g} %"
        f"{'' if q.graded == 'always' else '; graded ' + escape(q.graded)}]<br>"
        f"<input name='{escape(q.id)}' id='answer-{escape(q.id)}' type='text' inputmode='decimal' size='16'>"
        f" <code>{escape(q.id)}</code></label></p>" for q in QUESTIONS)
    script = _LAB_SCRIPT.replace("ANSWERS_URL", _js(f"{base}/api/lab/answers")).replace("SECRET", _js(token))
    return (f"<h2>The lab</h2><p>The handout is docs/lab/README.md; leave a question empty to skip it.</p>"
            f"<form id='lab'>{fields}<button type='submit'>Hand in</button></form>"
            f"<pre id='verdicts' aria-live='polite'></pre>{script}")

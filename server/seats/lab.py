"""The lab a class's seats answer (``docs/lab/README.md``): its questions, their truth, and the answers.

Each question is defined once here (:data:`QUESTIONS`: id, text, unit, tolerance); the handout, the
API (``GET /api/lab/questions``, ``POST /api/lab/answers``), the seat's page and the instructor's
grades (``GET /api/class/grades.csv``) read it. An answer is graded against its seat's hidden truth
*at the time it is given* (the payload-change question against the mass the instructor set last)
and stored, with that truth, in ``<data_dir>/seats/<seat id>/lab-answers.json``, rewritten whole
and renamed into place (a reader never sees half a file); every attempt is kept. The seat's reply
says whether each answer is within tolerance and never what the truth is.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from flexarm_core.config.params import omega0_from_tip_mass
from server.records.atomic import read_json, write_json_atomic
from server.seats.seat import SeatLab

ANSWERS_FILE = "lab-answers.json"
#: max |P''(tau)| of the degree-9 rest-to-rest polynomial (flexarm_core.control.trajectory): P'' = 2520 u^3 q with
#: u = tau (1 - tau), q = 1 - 2 tau, largest where 3 q^2 = 2 u, i.e. u = 3/14, q = 1/sqrt(7)
PEAK_ACCELERATION_FACTOR = 2520.0 * (3.0 / 14.0) ** 3 / math.sqrt(7.0)

Truth = Literal["omega0", "tip_mass", "deflection", "payload_omega0", "rig"]
Mark = Literal["within tolerance", "outside tolerance", "not graded"]


@dataclasses.dataclass(frozen=True)
class Question:
    """One question of the lab: an answer ``a`` is right when ``|a - truth| <= rel_tolerance * truth``."""

    id: str
    text: str
    unit: str
    rel_tolerance: float
    truth: Truth  # which of the seat's hidden figures grades it
    graded: str = "always"  # when it is graded

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "text": self.text, "unit": self.unit, "tolerance_pct": self.rel_tolerance * 100,
                "graded": self.graded}


# The tolerances (justified in docs/lab/README.md, "Tolerances"): no accepted identification is more than
# 2 % off the truth over the whole mass range, with or without a payload change (docs/results.md, trust
# figures); the mass goes as 1/omega0^2 and so does the deflection, so an omega0 2 % off puts them 4 % off.
QUESTIONS: tuple[Question, ...] = (
    Question("omega0", "Your arm's natural frequency omega0, identified from a run of your seat.",
             "rad/s", 0.02, "omega0"),
    Question("tip_mass", "Your arm's tip mass, derived from your omega0 with m = c / (L^2 omega0^2).",
             "kg", 0.05, "tip_mass"),
    Question("deflection_predicted", "Predicted peak link deflection |theta_m - theta_t| of the first move, "
             "with the controller tuned for your omega0: A * 9.372 / (T^2 omega0^2).", "rad", 0.05, "deflection"),
    Question("deflection_measured", "Measured peak |theta_m - theta_t| of your run's first move (from its "
             "data.csv, between the move's t_start and window_end in the summary).", "rad", 0.05, "deflection"),
    Question("payload_omega0", "After your instructor changed your arm's payload: its new omega0.",
             "rad/s", 0.02, "payload_omega0"),
    Question("rig_omega0", "The rig's omega0, identified in your slot on it.", "rad/s", 0.02, "rig",
             graded="only when the class has a rig configured"),
)
BY_ID = {q.id: q for q in QUESTIONS}


class AnswerError(ValueError):
    """A body that cannot be graded: ``problems`` names each wrong entry."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems) + f" (questions are {', '.join(BY_ID)})")
        self.problems = problems


def truth_of(seat: SeatLab, question: Question) -> float | None:
    """The seat's hidden figure that grades ``question`` now, or None where there is none (the rig's)."""
    plant = seat.config.plant
    trajectory = seat.config.trajectory
    initial = seat.initial_tip_mass_kg
    if question.truth == "omega0":
        return omega0_from_tip_mass(initial, stiffness=plant.stiffness, length=plant.length)
    if question.truth == "tip_mass":
        return initial
    if question.truth == "deflection":
        return peak_deflection(omega0_from_tip_mass(initial, stiffness=plant.stiffness, length=plant.length),
                               amplitude_rad=trajectory.amplitude, move_time_s=trajectory.move_time)
    if question.truth == "payload_omega0":
        return omega0_from_tip_mass(seat.tip_mass_kg, stiffness=plant.stiffness, length=plant.length)
    # the rig's omega0: the reference the instructor set (--rig-omega0: the emulator's configuration, or the
    # operator's measured value for a real rig); None (not graded) without one
    return seat.settings.rig_omega0


def peak_deflection(omega0_rad_s: float, *, amplitude_rad: float, move_time_s: float) -> float:
    """Peak link deflection [rad] of a rest-to-rest move tracked exactly: theta_m - theta_t =
    theta_t'' / omega0^2 (the link model, m L^2 theta_t'' = c (theta_m - theta_t)), at the move's peak
    tip acceleration A * 9.372 / T^2."""
    return abs(amplitude_rad) * PEAK_ACCELERATION_FACTOR / (move_time_s**2 * omega0_rad_s**2)


def parse_answers(answers: Any) -> dict[str, float]:
    """The answers of a body's ``answers``; AnswerError names every unknown id and non-numeric value."""
    if not isinstance(answers, Mapping) or not answers:
        raise AnswerError(["'answers' must be a non-empty object {question id: number}"])
    problems, out = [], {}
    for key, value in answers.items():
        if key not in BY_ID:
            problems.append(f"no question {key!r}")
        elif isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            problems.append(f"{key}: {value!r} is not a finite number (in {BY_ID[key].unit})")
        else:
            out[key] = float(value)
    if problems:
        raise AnswerError(problems)
    return out


def grade(question: Question, answer: float, truth: float | None) -> Mark:
    if truth is None:
        return "not graded"
    return "within tolerance" if abs(answer - truth) <= question.rel_tolerance * abs(truth) else "outside tolerance"


class LabBook:
    """Every seat's answers, one file per seat beside its runs (read once, then kept: the overview asks
    for them at every refresh); one writer at a time."""

    def __init__(self, data_dir: str | Path) -> None:
        self.data_dir = Path(data_dir)
        self._lock = threading.Lock()
        self._attempts: dict[str, list[dict[str, Any]]] = {}  # seat id -> its answers, as in its file

    def path(self, seat: SeatLab) -> Path:
        return self.data_dir / "seats" / seat.id / ANSWERS_FILE

    def attempts(self, seat: SeatLab) -> list[dict[str, Any]]:
        """The seat's answers, oldest first: ``{time, question, answer, truth, verdict}`` each."""
        with self._lock:
            return list(self._load(seat))

    def _load(self, seat: SeatLab) -> list[dict[str, Any]]:
        if seat.id not in self._attempts:  # an earlier server's answers, if it had the same data dir
            path = self.path(seat)
            self._attempts[seat.id] = list(read_json(path)["attempts"]) if path.is_file() else []
        return self._attempts[seat.id]

    def submit(self, seat: SeatLab, answers: Any) -> list[dict[str, Any]]:
        """Grade and store ``answers`` (AnswerError before anything is stored); the seat's reply, no truth."""
        parsed = parse_answers(answers)
        now = datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")
        graded: list[dict[str, Any]] = []
        for qid, value in parsed.items():
            question = BY_ID[qid]
            truth = truth_of(seat, question)
            graded.append({"time": now, "question": qid, "answer": value, "truth": truth,
                           "verdict": grade(question, value, truth)})
        with self._lock:
            attempts = self._load(seat) + graded
            write_json_atomic(self.path(seat), {"seat": seat.id, "attempts": attempts})
            self._attempts[seat.id] = attempts  # only once the file holds them
        tries = {qid: sum(a["question"] == qid for a in attempts) for qid in parsed}
        return [{"question": g["question"], "answer": g["answer"], "verdict": g["verdict"],
                 "within_tolerance": g["verdict"] == "within tolerance" if g["truth"] is not None else None,
                 "tolerance_pct": BY_ID[g["question"]].rel_tolerance * 100, "attempt": tries[g["question"]]}
                for g in graded]

    def summary(self, seat: SeatLab) -> dict[str, int]:
        """``{answered, correct}``: questions answered at least once, and those whose latest answer is right."""
        latest = {a["question"]: a["verdict"] for a in self.attempts(seat)}
        return {"answered": len(latest), "correct": sum(v == "within tolerance" for v in latest.values()),
                "questions": len(QUESTIONS)}

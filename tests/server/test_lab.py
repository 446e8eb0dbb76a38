"""The lab on a real server with seats: answers graded against each seat's hidden truth, the grades the
instructor's alone."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import server.seats.lab as lab_module
from flexarm_core import Config
from server.api.origin import AccessPolicy
from server.client import Lab as Client
from server.seats.lab import ANSWERS_FILE, QUESTIONS, LabBook
from tests.server.conftest import LiveServer, settings_for

TOKEN = "operator-token-for-lab-tests-0123456789"
OPERATOR = {"Authorization": f"Bearer {TOKEN}"}
SEED = 2024
#: the default link (plant.stiffness 1.6 N m/rad, plant.length 0.5 m) and move (1 rad in 1 s): the truth
#: computed here independently of server.seats.lab
STIFFNESS, LENGTH, AMPLITUDE, MOVE_TIME = 1.6, 0.5, 1.0, 1.0
BROWSER_MS = 300_000  # a page load and a reply on a loaded machine: a bound, not a wait


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    live = LiveServer(settings_for(tmp_path_factory.mktemp("lab"), seats=4, class_seed=SEED,
                                   operator_token=TOKEN)).start()
    yield live
    live.stop()


def listing(server: LiveServer) -> list[dict[str, Any]]:
    response = server.client.get("/api/class", headers=OPERATOR)
    assert response.status_code == 200, response.text
    seats: list[dict[str, Any]] = response.json()["seats"]
    return seats


def grades(server: LiveServer) -> list[dict[str, str]]:
    response = server.client.get("/api/class/grades.csv", headers=OPERATOR)
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert response.text.splitlines()[0] == "seat,student,question,answer,truth,verdict,time"
    return rows


def answer(server: LiveServer, token: str, answers: Any) -> Any:
    return server.client.post("/api/lab/answers", json={"answers": answers}, headers=bearer(token))


def peak_acceleration(amplitude: float, move_time: float) -> float:
    """max |theta_t''| [rad/s^2] of the degree-9 rest-to-rest move, numerically (P = 126 t^5 - 420 t^6 ...)."""
    tau = np.linspace(0.0, 1.0, 200_001)
    second = np.polyval(np.polyder(np.array([70.0, -315.0, 540.0, -420.0, 126.0, 0, 0, 0, 0, 0]), 2), tau)
    return float(amplitude * np.max(np.abs(second)) / move_time**2)


def test_answers_are_graded_against_the_seats_truth_and_the_csv_holds_them(server: LiveServer) -> None:
    seat = listing(server)[0]
    server.client.patch(f"/api/class/seats/{seat['id']}", json={"student": "Ada Lovelace"}, headers=OPERATOR)
    omega0 = math.sqrt(STIFFNESS / (seat["tip_mass"] * LENGTH**2))
    assert math.isclose(seat["true_omega0"], omega0, rel_tol=1e-12)
    deflection = peak_acceleration(AMPLITUDE, MOVE_TIME) / omega0**2
    given = {"omega0": omega0 * 1.015,  # 1.5 % off: inside the 2 %
             "tip_mass": seat["tip_mass"] * 1.08,  # 8 % off: outside the 5 %
             "deflection_predicted": deflection * 0.97,  # 3 % off: inside the 5 %
             "rig_omega0": 15.0}  # no rig in this class: not graded
    reply = answer(server, seat["token"], given)
    assert reply.status_code == 200, reply.text
    verdicts = {r["question"]: (r["verdict"], r["within_tolerance"], r["attempt"]) for r in reply.json()["results"]}
    assert verdicts == {"omega0": ("within tolerance", True, 1), "tip_mass": ("outside tolerance", False, 1),
                        "deflection_predicted": ("within tolerance", True, 1),
                        "rig_omega0": ("not graded", None, 1)}
    # the reply names no truth: neither the figures nor a key that would hold them
    for truth in (omega0, seat["tip_mass"], deflection):
        assert repr(truth) not in reply.text and f"{truth:.4g}" not in reply.text
    assert "truth" not in reply.text
    # the CSV holds every answer with the truth it was graded against
    mine = [r for r in grades(server) if r["seat"] == seat["id"]]
    assert [(r["question"], float(r["answer"]), r["verdict"], r["student"]) for r in mine] == [
        (q, v, verdicts[q][0], "Ada Lovelace") for q, v in given.items()]
    truths = {r["question"]: r["truth"] for r in mine}
    assert math.isclose(float(truths["omega0"]), omega0, rel_tol=1e-12)
    assert float(truths["tip_mass"]) == seat["tip_mass"]
    assert math.isclose(float(truths["deflection_predicted"]), deflection, rel_tol=1e-6)  # grid max vs closed form
    assert truths["rig_omega0"] == ""
    # a later answer is another attempt; the overview counts each question's latest answer
    again = answer(server, seat["token"], {"tip_mass": seat["tip_mass"] * 0.99})
    assert again.json()["results"][0]["attempt"] == 2 and again.json()["results"][0]["within_tolerance"] is True
    assert len([r for r in grades(server) if r["seat"] == seat["id"]]) == 5
    assert listing(server)[0]["lab"] == {"answered": 4, "correct": 3, "questions": len(QUESTIONS)}


def test_the_payload_question_is_graded_against_the_mass_after_the_change(server: LiveServer) -> None:
    seat = listing(server)[1]
    before = math.sqrt(STIFFNESS / (seat["tip_mass"] * LENGTH**2))
    after = math.sqrt(STIFFNESS / (0.05 * LENGTH**2))
    assert server.client.patch(f"/api/class/seats/{seat['id']}", json={"tip_mass_kg": 0.05},
                               headers=OPERATOR).status_code == 200
    try:
        reply = answer(server, seat["token"], {"payload_omega0": before, "omega0": before})
        assert [r["verdict"] for r in reply.json()["results"]] == ["outside tolerance", "within tolerance"]
        reply = answer(server, seat["token"], {"payload_omega0": after * 1.01})
        assert reply.json()["results"][0]["verdict"] == "within tolerance"
        rows = [r for r in grades(server) if r["seat"] == seat["id"] and r["question"] == "payload_omega0"]
        assert [math.isclose(float(r["truth"]), after, rel_tol=1e-12) for r in rows] == [True, True]
    finally:
        server.client.patch(f"/api/class/seats/{seat['id']}", json={"tip_mass_kg": seat["tip_mass"]},
                            headers=OPERATOR)


def test_a_bad_body_is_422_and_stores_nothing(server: LiveServer, tmp_path_factory: pytest.TempPathFactory) -> None:
    seat = listing(server)[2]
    before = grades(server)
    for answers, named in (({"omega": 15.0}, "omega"), ({"omega0": "fifteen"}, "omega0"),
                           ({"omega0": True}, "omega0"), ({"omega0": 15.0, "nope": 1.0}, "nope"), ({}, "answers"),
                           ([15.0], "answers")):
        reply = answer(server, seat["token"], answers)
        assert reply.status_code == 422, (answers, reply.text)
        assert named in reply.text, (answers, reply.text)
        if answers and isinstance(answers, dict):  # an unknown id or a non-number: the allowed ids are named
            assert all(q.id in reply.text for q in QUESTIONS), reply.text
    extra = server.client.post("/api/lab/answers", json={"answers": {"omega0": 15.0}, "x": 1},
                               headers=bearer(seat["token"]))
    nan = server.client.post("/api/lab/answers", content=b'{"answers": {"omega0": NaN}}',
                             headers={**bearer(seat["token"]), "content-type": "application/json"})
    assert extra.status_code == 422 and nan.status_code == 422
    assert grades(server) == before
    assert not (server.settings.data_dir / "seats" / seat["id"] / ANSWERS_FILE).exists()
    assert listing(server)[2]["lab"]["answered"] == 0


def test_the_grades_are_the_instructors_and_a_seat_sees_only_its_own(server: LiveServer) -> None:
    a, b = listing(server)[0], listing(server)[3]  # b answers nothing before this test
    assert answer(server, a["token"], {"omega0": 1.0}).status_code == 200
    for seat in (a, b):
        refused = server.client.get("/api/class/grades.csv", headers=bearer(seat["token"]))
        assert refused.status_code == 403 and "omega0" not in refused.text
    assert server.client.get("/api/class/grades.csv").status_code == 401
    # another seat's answers reach no reply of b's: its first answer is its first attempt
    reply = answer(server, b["token"], {"omega0": 1.0})
    assert reply.json() == {"seat": b["id"], "results": [{"question": "omega0", "answer": 1.0,
                            "verdict": "outside tolerance", "within_tolerance": False, "tolerance_pct": 2.0,
                            "attempt": 1}]}
    # the operator is no seat: it answers nothing
    assert server.client.post("/api/lab/answers", json={"answers": {"omega0": 1.0}},
                              headers=OPERATOR).status_code == 403
    # the questions name no seat: every seat, the operator and a token-less reader read them
    for headers in (bearer(a["token"]), OPERATOR, {}):
        questions = server.client.get("/api/lab/questions", headers=headers)
        assert questions.status_code == 200
        assert [q["id"] for q in questions.json()["questions"]] == [q.id for q in QUESTIONS]
    assert server.client.post("/api/lab/answers", json={"answers": {"omega0": 1.0}}).status_code == 401


def test_a_seat_that_follows_the_handout_answers_within_tolerance(server: LiveServer) -> None:
    seat = listing(server)[2]
    lab = Client(server.url, token=seat["token"])
    try:
        first = lab.start(duration_s=1.5)
        lab.wait(first, timeout_s=60)
        omega0 = lab.record(first)["summary"]["omega0_estimate"]
        tip_mass = STIFFNESS / (LENGTH**2 * omega0**2)
        predicted = AMPLITUDE * 9.372 / (MOVE_TIME**2 * omega0**2)  # the handout's formula, as a student types it
        tuned = lab.start(duration_s=3.0, params={"controller": {"omega0_initial": omega0}})
        lab.wait(tuned, timeout_s=60)
        move = lab.record(tuned)["summary"]["moves"][0]
        data = lab.data(tuned)
    finally:
        lab.close()
    window = (data["t"] >= move["t_start"]) & (data["t"] < move["window_end"])
    measured = float(np.max(np.abs(data["theta_m"][window] - data["theta_t"][window])))
    reply = answer(server, seat["token"], {"omega0": omega0, "tip_mass": tip_mass,
                                           "deflection_predicted": predicted, "deflection_measured": measured})
    assert reply.status_code == 200, reply.text
    assert {r["question"]: r["verdict"] for r in reply.json()["results"]} == dict.fromkeys(
        ("omega0", "tip_mass", "deflection_predicted", "deflection_measured"), "within tolerance"), (
        omega0, seat["true_omega0"], measured, json.dumps(move))


@pytest.mark.browser
@pytest.mark.timeout(900)  # page loads at up to BROWSER_MS each on a loaded machine
def test_the_seats_page_has_the_questions_and_hands_them_in(server: LiveServer, shared_chromium: Any) -> None:
    from web.browser import chromium_available, chromium_context

    seat = listing(server)[1]
    page = server.client.get(f"/seat/{seat['id']}", params={"token": seat["token"]})
    assert page.status_code == 200 and all(f"name='{q.id}'" in page.text for q in QUESTIONS)
    assert "within 2 %" in page.text and "graded only when the class has a rig configured" in page.text
    if not chromium_available():
        pytest.skip("the form's submission needs /usr/bin/chromium and playwright")
    omega0 = math.sqrt(STIFFNESS / (seat["tip_mass"] * LENGTH**2))
    before = len([r for r in grades(server) if r["seat"] == seat["id"]])
    with chromium_context(browser=shared_chromium) as context:
        browser = context.new_page()
        browser.goto(seat["url"], timeout=BROWSER_MS)
        browser.fill("#answer-omega0", repr(omega0 * 0.99))
        browser.fill("#answer-tip_mass", repr(seat["tip_mass"] * 2))
        browser.get_by_role("button", name="Hand in").click()
        browser.wait_for_function("() => document.getElementById('verdicts').textContent !== ''",
                                  timeout=BROWSER_MS)
        shown = browser.text_content("#verdicts")
        browser.fill("#answer-omega0", "fifteen")
        browser.get_by_role("button", name="Hand in").click()
        browser.wait_for_function("() => document.getElementById('verdicts').textContent.startsWith('refused')",
                                  timeout=BROWSER_MS)
        refused = browser.text_content("#verdicts")
    assert shown is not None and "omega0: within tolerance" in shown and "tip_mass: outside tolerance" in shown
    assert refused is not None and "omega0" in refused
    rows = [r for r in grades(server) if r["seat"] == seat["id"]][before:]  # the CSV is in seat order
    assert [(r["seat"], r["question"], r["verdict"]) for r in rows] == [
        (seat["id"], "omega0", "within tolerance"), (seat["id"], "tip_mass", "outside tolerance")]


def test_a_seats_page_and_its_answers_pass_the_browser_checks_nothing_else_does() -> None:
    policy = AccessPolicy(bind_host="127.0.0.1", allowed_hosts=[], allowed_origins=[], session_token="s" * 32)
    own = {"host": ["127.0.0.1:8000"], "origin": ["http://127.0.0.1:8000"], "sec-fetch-site": ["same-origin"]}
    seat = {"authorization": ["Bearer a-seat-secret"]}

    def check(method: str, path: str, headers: dict[str, list[str]], query: str = "") -> int | None:
        refusal = policy.check(method=method, path=path, query=query, headers=headers, websocket=False,
                               needs_session=method != "GET")
        return None if refusal is None else refusal.status

    # the seat's page opens with the seat's secret in its URL (the page checks it); elsewhere that is refused
    assert check("GET", "/seat/seat-01", {"host": own["host"]}, "token=a-seat-secret") is None
    assert check("GET", "/", {"host": own["host"]}, "token=a-seat-secret") == 403
    # its form's post with a Bearer credential needs no session; without one, or on another route, it does
    assert check("POST", "/api/lab/answers", {**own, **seat}) is None
    assert check("POST", "/api/lab/answers", own) == 403
    assert check("POST", "/api/run/start", {**own, **seat}) == 403
    # a page of another site is refused with it all the same
    assert check("POST", "/api/lab/answers", {**own, **seat, "origin": ["http://evil.example"]}) == 403


def test_an_answer_whose_file_cannot_be_written_is_not_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seat: Any = SimpleNamespace(id="seat-01", config=Config(), initial_tip_mass_kg=0.03, tip_mass_kg=0.03)
    book = LabBook(tmp_path)
    book.submit(seat, {"omega0": 14.6})
    before = book.path(seat).read_bytes()

    def disk_full(path: Path, obj: Any) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(lab_module, "write_json_atomic", disk_full)
    with pytest.raises(OSError):
        book.submit(seat, {"tip_mass": 0.03})
    # the file and what the overview is told are both the first answer alone
    assert book.path(seat).read_bytes() == before
    assert [a["question"] for a in book.attempts(seat)] == ["omega0"]
    assert [a["question"] for a in LabBook(tmp_path).attempts(seat)] == ["omega0"]  # a new server reads the same

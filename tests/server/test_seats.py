"""A class of seats on a real server: each seat's secret reaches that seat alone, and nothing else does."""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import scipy.io
from websockets.sync.client import connect

from server.api.stream_hub import SLOT_EPS
from server.cli import build_parser
from server.client import Lab as Client
from server.client import LabError
from server.seats import seat_masses
from server.settings import Settings
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.serverproc import ServerProcess

TOKEN = "operator-token-for-seat-tests-0123456789"
OPERATOR = {"Authorization": f"Bearer {TOKEN}"}
SEED = 1234


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def classroom(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("class"), seats=3, class_seed=SEED,
                                     operator_token=TOKEN)).start()
    yield server
    server.stop()


@pytest.fixture
def seats(classroom: LiveServer) -> Iterator[list[dict[str, Any]]]:
    listing = classroom.client.get("/api/class", headers=OPERATOR)
    assert listing.status_code == 200, listing.text
    yield listing.json()["seats"]
    classroom.client.post("/api/class/stop", headers=OPERATOR)
    for seat in listing.json()["seats"]:
        classroom.client.post(f"/api/class/seats/{seat['id']}/reset", headers=OPERATOR)


def seat_state(server: LiveServer, token: str) -> dict[str, Any]:
    response = server.client.get("/api/state", headers=bearer(token))
    assert response.status_code == 200, response.text
    result: dict[str, Any] = response.json()
    return result


def test_two_seats_cannot_see_or_change_each_other(classroom: LiveServer, seats: list[dict[str, Any]]) -> None:
    a, b = seats[0]["token"], seats[1]["token"]
    started = classroom.client.post("/api/run/start", json={"duration_s": 30.0}, headers=bearer(a))
    assert started.status_code == 200, started.text
    run_a = started.json()["run_id"]
    wait_for(lambda: seat_state(classroom, a).get("t"), what="seat A's first sample")
    # state: B and the ordinary arm are idle while A runs; B's state names no run of A's
    assert seat_state(classroom, a)["phase"] == "running" and seat_state(classroom, a)["run_id"] == run_a
    assert seat_state(classroom, b)["phase"] == "idle" and seat_state(classroom, b)["run_id"] is None
    assert classroom.state()["phase"] == "idle" and classroom.state()["run_id"] != run_a
    # commands: B's stop, payload and e-stop act on B alone
    assert classroom.client.post("/api/run/stop", headers=bearer(b)).status_code == 409  # B has no run
    assert classroom.client.post("/api/run/payload", json={"tip_mass_kg": 0.05}, headers=bearer(b)).status_code == 409
    assert classroom.client.post("/api/run/estop", headers=bearer(b)).status_code == 200
    assert seat_state(classroom, b)["phase"] == "fault" and seat_state(classroom, a)["phase"] == "running"
    assert classroom.client.post("/api/run/reset", headers=bearer(b)).status_code == 200
    # records: A's run is in A's list alone, and B (or a token-less reader) cannot open it
    assert [r["id"] for r in classroom.client.get("/api/runs", headers=bearer(a)).json()["runs"]] == [run_a]
    assert classroom.client.get("/api/runs", headers=bearer(b)).json()["total"] == 0
    for headers in (bearer(b), {}):
        for path in (f"/api/runs/{run_a}", f"/api/runs/{run_a}/data.csv", f"/api/runs/{run_a}/data.mat"):
            assert classroom.client.get(path, headers=headers).status_code == 404, (path, headers)
        assert run_a not in classroom.client.get("/api/runs", headers=headers).text
    # stream: each seat's stream carries its own run
    for token, run_id in ((a, run_a), (b, None)):
        with connect(f"{classroom.ws_url}/api/stream?rate_hz=20", additional_headers=bearer(token),
                     open_timeout=10) as ws:
            frame = json.loads(ws.recv(timeout=10))
            assert frame["run_id"] == run_id and frame["phase"] == ("running" if run_id else "idle")
    # a payload on A changes A's run (the change is in A's parameter log), B still has no run
    assert classroom.client.post("/api/run/payload", json={"tip_mass_kg": 0.05}, headers=bearer(a)).status_code == 200
    assert classroom.client.post("/api/run/stop", headers=bearer(a)).status_code == 200
    record = classroom.client.get(f"/api/runs/{run_a}", headers=bearer(a)).json()
    assert record["status"] == "stopped" and record["seat"] == seats[0]["id"]
    assert [e["changes"] for e in record["param_log"]] == [{"plant.tip_mass": 0.05}]
    assert classroom.client.get("/api/runs", headers=bearer(b)).json()["total"] == 0


def test_a_seats_stream_carries_each_of_its_samples_once_its_truth_hidden(classroom: LiveServer,
                                                                         seats: list[dict[str, Any]]) -> None:
    a, b = seats[0]["token"], seats[1]["token"]
    run_a = classroom.client.post("/api/run/start", json={"duration_s": 30.0}, headers=bearer(a)).json()["run_id"]
    run_b = classroom.client.post("/api/run/start", json={"duration_s": 30.0}, headers=bearer(b)).json()["run_id"]
    wait_for(lambda: seat_state(classroom, a).get("t"), what="seat A's first sample")
    rate_hz = 50.0
    with connect(f"{classroom.ws_url}/api/stream?rate_hz={rate_hz:g}", additional_headers=bearer(a),
                 open_timeout=10) as ws:
        frames = [json.loads(ws.recv(timeout=10)) for _ in range(40)]
    assert {f["run_id"] for f in frames} == {run_a} and run_b != run_a  # B's rows share the ring, not A's stream
    # each frame one sample of A's ring, on the stream's slots of run time: none sent twice, none skipped
    # (the seat's state, sent per wall-clock slot, repeats the sample the server drained last, 10 a second);
    # the first is whichever sample came first after the stream opened, on its slot or not
    slots = np.floor(np.array([f["t"] for f in frames]) * rate_hz + SLOT_EPS)  # the hub's own slot rule
    assert (np.diff(slots) == 1).all(), slots
    assert all(f["theta_t_true"] is None and f["omega0_true"] is None for f in frames)


def test_a_request_without_a_seat_secret_never_reaches_a_seat(classroom: LiveServer,
                                                              seats: list[dict[str, Any]]) -> None:
    a = seats[0]["token"]
    # the ordinary arm, token-less and with the operator's token, is the ordinary arm
    arm = classroom.client.post("/api/run/start", json={"mode": "fast", "duration_s": 0.2}, headers=OPERATOR)
    assert arm.status_code == 200, arm.text
    classroom.lab.wait_run_ended(arm.json()["run_id"], timeout_s=30)
    assert seat_state(classroom, a)["phase"] == "idle"
    mine = classroom.client.get("/api/runs", headers=bearer(a)).json()["runs"]
    assert all(r["seat"] == seats[0]["id"] for r in mine) and arm.json()["run_id"] not in json.dumps(mine)
    assert classroom.client.get(f"/api/runs/{arm.json()['run_id']}", headers=bearer(a)).status_code == 404
    # a secret that is not a seat's (a seat's with a character more) is no seat's and no operator's
    wrong = bearer(a + "x")
    assert classroom.client.post("/api/run/start", json={"duration_s": 1.0}, headers=wrong).status_code == 401
    assert seat_state(classroom, a)["phase"] == "idle"
    # a seat's secret reaches nothing but its seat: every other path refuses it
    for method, path in (("GET", "/api/jobs"), ("POST", "/api/experiments"), ("POST", "/api/sweeps"),
                         ("GET", "/api/class"), ("GET", "/")):
        response = classroom.client.request(method, path, headers=bearer(a), json={"seeds": 1})
        assert response.status_code == 403 and "seat" in response.json()["detail"], (method, path, response.text)


def test_a_seats_parameters_are_its_own(classroom: LiveServer, seats: list[dict[str, Any]]) -> None:
    a, b = bearer(seats[0]["token"]), bearer(seats[1]["token"])
    ordinary = classroom.client.get("/api/params").json()
    changed = classroom.client.patch("/api/params", json={"controller": {"omega0_initial": 12.5}}, headers=a)
    assert changed.status_code == 200 and changed.headers["flexarm-applied-to"] == "default"
    assert classroom.client.get("/api/params", headers=a).json()["controller"]["omega0_initial"] == 12.5
    assert classroom.client.get("/api/params", headers=b).json()["controller"]["omega0_initial"] != 12.5
    assert classroom.client.get("/api/params").json() == ordinary
    assert "tip_mass" not in classroom.client.get("/api/params", headers=a).json()["plant"]
    hidden = classroom.client.patch("/api/params", json={"plant": {"tip_mass": 0.03}}, headers=a)
    assert hidden.status_code == 422 and "hidden" in hidden.text
    # during a run a change reaches that seat's run and its record's parameter log
    run_id = classroom.client.post("/api/run/start", json={"duration_s": 30.0}, headers=a).json()["run_id"]
    mid = classroom.client.patch("/api/params", json={"controller": {"outer_pole": 11.0}}, headers=a)
    assert mid.status_code == 200 and mid.headers["flexarm-applied-to"] == "run", mid.text
    assert classroom.client.post("/api/run/stop", headers=a).status_code == 200
    log = classroom.client.get(f"/api/runs/{run_id}", headers=a).json()["param_log"]
    assert [e["changes"] for e in log] == [{"controller.outer_pole": 11.0}]
    assert classroom.client.patch("/api/params", json={"controller": {"omega0_initial": 9.0}}, headers=a).is_success


def test_a_seat_token_gets_403_on_the_class(classroom: LiveServer, seats: list[dict[str, Any]]) -> None:
    for seat in seats:
        for method, path in (("GET", "/api/class"), ("GET", "/api/class/records.zip"), ("POST", "/api/class/stop"),
                             ("PATCH", f"/api/class/seats/{seat['id']}")):
            response = classroom.client.request(method, path, headers=bearer(seat["token"]), json={})
            assert response.status_code == 403, (method, path, response.text)
            assert seat["token"] not in response.text and seats[-1]["token"] not in response.text
    assert classroom.client.get("/api/class").status_code == 401


def test_the_class_is_recreated_from_its_seed(classroom: LiveServer, seats: list[dict[str, Any]],
                                              tmp_path_factory: pytest.TempPathFactory) -> None:
    masses = [s["tip_mass"] for s in seats]
    assert masses == seat_masses(SEED, 3)
    assert seat_masses(SEED, 5)[:3] == masses  # a larger class keeps the first seats' masses
    assert seat_masses(SEED + 1, 3) != masses
    again = LiveServer(settings_for(tmp_path_factory.mktemp("again"), seats=3, class_seed=SEED,
                                    operator_token=TOKEN)).start()
    try:
        other = again.client.get("/api/class", headers=OPERATOR).json()["seats"]
    finally:
        again.stop()
    assert [s["tip_mass"] for s in other] == masses
    assert {s["token"] for s in other}.isdisjoint({s["token"] for s in seats})  # secrets are new each start


def test_a_seat_hides_its_mass_and_the_instructor_sees_it(classroom: LiveServer, seats: list[dict[str, Any]]) -> None:
    seat = seats[2]
    lab = Client(classroom.url, token=seat["token"])  # the ordinary client, unchanged, on a seat
    try:
        with pytest.raises(LabError) as refused:
            lab.start(params={"plant": {"tip_mass": 0.03}})
        assert refused.value.status == 422 and "hidden" in str(refused.value)
        run_id = lab.start(duration_s=1.0)
        lab.wait(run_id, timeout_s=60)
        record = lab.record(run_id)
        data = lab.data(run_id)
    finally:
        lab.close()
    # every period of the run is in the record, the truth in none of what the seat sees
    assert record["status"] == "finished" and record["samples"] == 500 == data["t"].size
    assert np.isnan(data["omega0_true"]).all() and np.isnan(data["theta_t_true"]).all()
    assert "tip_mass" not in record["params"]["plant"] and "simulation_only" not in json.dumps(record["summary"])
    true_omega0 = seat["true_omega0"]
    # identified within 2 %: the estimator's accepted window on a noiseless-enough sim is within 1 % (summary
    # t_within_1pct), the estimate shown is the last window's
    assert math.isclose(record["summary"]["omega0_estimate"], true_omega0, rel_tol=0.02)
    # the instructor names the seat, changes its hidden mass, and downloads the class
    changed = classroom.client.patch(f"/api/class/seats/{seat['id']}", json={"student": "Ada Lovelace",
                                                                              "tip_mass_kg": 0.02}, headers=OPERATOR)
    assert changed.status_code == 200 and changed.json()["student"] == "Ada Lovelace"
    assert changed.json()["tip_mass"] == 0.02
    archive = classroom.client.get("/api/class/records.zip", headers=OPERATOR)
    assert archive.status_code == 200
    with zipfile.ZipFile(io.BytesIO(archive.content)) as zf:
        names = zf.namelist()
        assert f"{seat['id']}_Ada_Lovelace.mat" in names
        mat = scipy.io.loadmat(io.BytesIO(zf.read(f"{seat['id']}_Ada_Lovelace.mat")), simplify_cells=True)
        index = json.loads(zf.read("index.json"))
    assert mat["t"].size == 500
    assert mat["metadata"]["truth"]["tip_mass_kg"] == seat["tip_mass"]
    assert [s["seat"] for s in index["seats"]] == [s["id"] for s in seats]
    classroom.client.patch(f"/api/class/seats/{seat['id']}", json={"student": "", "tip_mass_kg": seat["tip_mass"]},
                           headers=OPERATOR)


def test_the_instructor_stops_every_seat(classroom: LiveServer, seats: list[dict[str, Any]]) -> None:
    for seat in seats:
        assert classroom.client.post("/api/run/start", json={"duration_s": 30.0},
                                     headers=bearer(seat["token"])).status_code == 200
    stopped = classroom.client.post("/api/class/stop", headers=OPERATOR)
    assert stopped.status_code == 200 and stopped.json()["stopped"] == [s["id"] for s in seats]
    listing = classroom.client.get("/api/class", headers=OPERATOR).json()
    assert [s["state"] for s in listing["seats"]] == ["stopped"] * len(seats)
    assert listing["loop"]["rows_lost"] == 0


def test_the_instructors_payload_change_reaches_the_arm_not_the_seats_record(classroom: LiveServer,
                                                                            seats: list[dict[str, Any]]) -> None:
    seat = seats[1]
    token = bearer(seat["token"])
    run_id = classroom.client.post("/api/run/start", json={"duration_s": 30.0}, headers=token).json()["run_id"]
    wait_for(lambda: (seat_state(classroom, seat["token"]).get("t") or 0) > 0.5, what="half a second of the run")
    changed = classroom.client.patch(f"/api/class/seats/{seat['id']}", json={"tip_mass_kg": 0.03}, headers=OPERATOR)
    assert changed.status_code == 200
    # the arm's truth follows at once (the instructor's listing), the seat's state shows none of it
    wait_for(lambda: math.isclose(classroom.client.get("/api/class", headers=OPERATOR).json()["seats"][1]
                                  ["true_omega0"], math.sqrt(1.6 / (0.03 * 0.5**2)), rel_tol=1e-9),
             what="the new true omega0 in the listing")  # default link: c = 1.6 N m/rad, L = 0.5 m
    assert seat_state(classroom, seat["token"])["omega0_true"] is None
    assert classroom.client.post("/api/run/stop", headers=token).status_code == 200
    record = classroom.client.get(f"/api/runs/{run_id}", headers=token).json()
    assert record["param_log"] == []
    assert not [e for e in record["summary"]["events"] if e["type"] == "payload_change"]
    text = json.dumps(record)
    assert '"instructor"' not in text and not re.search(r'tip_mass"?: 0\.03(?![0-9])', text)
    archive = classroom.client.get("/api/class/records.zip", headers=OPERATOR)
    with zipfile.ZipFile(io.BytesIO(archive.content)) as zf:
        mat = scipy.io.loadmat(io.BytesIO(zf.read(f"{seat['id']}.mat")), simplify_cells=True)
    change = mat["metadata"]["truth"]["payload_changes"]
    assert change["tip_mass_kg"] == 0.03 and change["t"] > 0.5  # one change: savemat makes it a struct
    classroom.client.patch(f"/api/class/seats/{seat['id']}", json={"tip_mass_kg": seat["tip_mass"]}, headers=OPERATOR)


def test_serve_starts_a_class_from_its_options(tmp_path_factory: pytest.TempPathFactory) -> None:
    args = vars(build_parser().parse_args(["serve", "--seats", "2", "--class-seed", "77"]))
    assert {k: args[k] for k in ("seats", "class_seed")} == {"seats": 2, "class_seed": 77}
    assert {"seats", "class_seed"} <= set(Settings.model_fields)  # serve passes options named as fields
    server = ServerProcess(tmp_path_factory.mktemp("served"), FLEXARM_SEATS="2", FLEXARM_CLASS_SEED="77",
                           FLEXARM_OPERATOR_TOKEN=TOKEN)
    try:
        listing = server.client.get("/api/class", headers=OPERATOR).json()
        assert [s["tip_mass"] for s in listing["seats"]] == seat_masses(77, 2)
    finally:
        out = server.close()
    assert "flexarm: class       2 seats (class seed 77)" in out

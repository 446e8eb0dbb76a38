"""The class's rig shared by a queue: real servers, the real loop and `flexarm rig` over loopback UDP.

Each seat's page polls ``GET /api/rig/queue`` every second; here :func:`poll` does it for the seats a
test keeps in contact. Runs on the rig are paced to the wall clock against an emulator in another
process, so these tests run alone (``timing``, as tests/server/test_hardware.py).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from flexarm_core import Config, apply_overrides
from server.io.rig_probe import REST_SPAN_QUANTA
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.test_hardware import start_rig

pytestmark = pytest.mark.timing
OPERATOR = "operator-token-for-the-rig-tests"
TS = 2e-3  # s, the class's sample time (the default)
RIG_MASS_KG = 0.03
RIG_OMEGA0 = apply_overrides(Config(), {"plant.tip_mass": RIG_MASS_KG}).plant.omega0  # the emulator's truth
# a run on the rig is paced against the emulator in another process: on these shared VMs a host stall can
# trip the held-voltage rule (tests/server/test_hardware.py); the queue's rules are what is under test here,
# so the backend rule waits 100 periods, and the bridge waits the largest read time for a late frame
RIG_SETTINGS: dict[str, Any] = {"watchdog_periods": 100, "rig_read_timeout_s": 5e-3}
ATTEMPTS = 3  # a run on the rig is repeated only when a host stall faulted it


def headers(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


class Class:
    """A server with seats and a rig queue, and the emulator it drives."""

    def __init__(self, tmp: Path, *rig_args: str, seats: int = 2, **settings: Any) -> None:
        self.rig, address = start_rig("--set", f"plant.tip_mass={RIG_MASS_KG}", *rig_args)
        self.live = LiveServer(settings_for(tmp, seats=seats, rig_address=address, operator_token=OPERATOR,
                                            rig_omega0=RIG_OMEGA0, **RIG_SETTINGS, **settings)).start()
        self.op = headers(OPERATOR)
        listing = self.live.client.get("/api/class", headers=self.op).json()["seats"]
        self.seats = {s["id"]: s for s in listing}
        self.tokens = {s["id"]: headers(s["token"]) for s in listing}

    def queue(self, seat: str | None = None) -> dict[str, Any]:
        reply = self.live.client.get("/api/rig/queue", headers=self.tokens[seat] if seat else self.op)
        assert reply.status_code == 200, reply.text
        body: dict[str, Any] = reply.json()
        return body

    def poll(self, *seats: str) -> dict[str, dict[str, Any]]:
        """Each of ``seats``'s page polls once (keeping it in contact); their answers by seat."""
        return {seat: self.queue(seat) for seat in seats}

    def until(self, seats: tuple[str, ...], probe: Any, *, what: str, timeout_s: float = 30.0) -> Any:
        """Poll ``seats`` every 0.2 s (their pages in contact) until ``probe(answers)`` is truthy."""
        def once() -> Any:
            answers = self.poll(*seats)
            time.sleep(0.2)
            return probe(answers)
        return wait_for(once, timeout_s=timeout_s, what=what)

    @contextlib.contextmanager
    def kept(self, seat: str) -> Iterator[None]:
        """``seat``'s page stays open (polls every 0.5 s, in a thread) while the block runs."""
        done = threading.Event()

        def poll() -> None:
            with httpx.Client(base_url=self.live.url, timeout=10) as client:
                while not done.wait(0.5):
                    client.get("/api/rig/queue", headers=self.tokens[seat])

        thread = threading.Thread(target=poll, daemon=True)
        thread.start()
        try:
            yield
        finally:
            done.set()
            thread.join(15)

    def record(self, seat: str, run_id: str) -> dict[str, Any]:
        reply = self.live.client.get(f"/api/runs/{run_id}", headers=self.tokens[seat])
        assert reply.status_code == 200, reply.text
        body: dict[str, Any] = reply.json()
        return body

    def close(self) -> None:
        self.live.stop()
        self.rig.kill()
        self.rig.wait(10)


@pytest.fixture(scope="module")
def short_slots(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Class]:
    room = Class(tmp_path_factory.mktemp("rig-short"), rig_slot_s=3.0)
    yield room
    room.close()


@pytest.fixture(scope="module")
def long_slots(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Class]:
    room = Class(tmp_path_factory.mktemp("rig-long"), seats=3, rig_slot_s=60.0, rig_grace_s=6.0)
    yield room
    room.close()


A, B, C = "seat-01", "seat-02", "seat-03"


def test_the_queue_hands_over_at_rest_and_0_v_and_a_slot_ends_on_time(short_slots: Class) -> None:
    room = short_slots
    for seat in (A, B):
        assert room.live.client.post("/api/rig/queue", headers=room.tokens[seat]).status_code == 200
    room.until((A, B), lambda q: q[A]["position"] == 0, what="seat-01's slot")
    # the second seat's start is refused while the first holds the slot, saying who and when its turn comes
    refused = room.live.client.post("/api/run/start", headers=room.tokens[B], json={"target": "rig"})
    assert refused.status_code == 409, refused.text
    assert "held by seat-01" in refused.json()["detail"] and "its turn in about" in refused.json()["detail"]
    started = room.live.client.post("/api/run/start", headers=room.tokens[A], json={"target": "rig", "duration_s": 60})
    assert started.status_code == 200, started.text
    run_id = started.json()["run_id"]
    room.until((A, B), lambda q: q[B]["position"] == 0, what="the slot to pass to seat-02")
    record = room.live.client.get(f"/api/runs/{run_id}", headers=room.tokens[A]).json()
    assert (record["kind"], record["seat"], record["backend"]) == ("rig", A, "udp")
    assert record["voltage_at_end"] == 0.0
    # the run was cut to what was left of the slot at its start: it ended by the slot's end, in its own
    # sample time (one period: the cut rounds the time left down to whole periods)
    assert record["duration"] <= record["slot_left_s"] <= 3.0 and record["duration_requested"] == 60
    assert record["samples"] * TS <= record["slot_left_s"] + TS
    handover = room.queue()["handovers"][-1]
    assert (handover["from"], handover["to"]) == (A, B), handover
    # the next slot began only after the run had left running (0 V written) and the rig passed its check at rest
    assert handover["zero_at"] <= handover["began_at"], handover
    quantum = Config().sensors.encoder_resolution
    health = room.queue()["rig"]["health"]
    assert health["ok"] and health["frames_received"] >= 0.5 * health["frames_sent"]
    assert health["theta_m_span_rad"] <= REST_SPAN_QUANTA * quantum
    # the seat that holds the slot drives the rig; the first no longer does
    assert room.live.client.post("/api/run/start", headers=room.tokens[A], json={"target": "rig"}).status_code == 409
    for seat in (A, B):
        room.live.client.delete("/api/rig/queue", headers=room.tokens[seat])


def test_the_rig_question_is_graded_against_the_rigs_reference(short_slots: Class) -> None:
    room = short_slots
    for _attempt in range(ATTEMPTS):  # again only when a host stall faulted the run (the watchdog's rule)
        assert room.live.client.post("/api/rig/queue", headers=room.tokens[A]).status_code == 200
        room.until((A,), lambda q: q[A]["position"] == 0, what="seat-01's slot")
        started = room.live.client.post("/api/run/start", headers=room.tokens[A], json={"target": "rig"})
        assert started.status_code == 200, started.text
        run_id = started.json()["run_id"]
        record = wait_for(lambda: (r := room.record(A, run_id))["status"] != "running" and r,  # noqa: B023
                          timeout_s=30, what="the rig run to end")
        room.live.client.delete("/api/rig/queue", headers=room.tokens[A])
        if record["status"] != "fault" or "loop stalled" not in (record.get("fault_reason") or ""):
            break
    # finished, or stopped by the desk at the slot's end (a loaded host's missed periods: docs/classroom.md)
    assert record["status"] in ("finished", "stopped"), record.get("fault_reason")
    omega0 = record["summary"]["omega0_estimate"]
    answers = room.live.client.post("/api/lab/answers", headers=room.tokens[A],
                                    json={"answers": {"rig_omega0": omega0}}).json()["results"]
    assert answers[0]["verdict"] == "within tolerance", (omega0, RIG_OMEGA0)
    wrong = room.live.client.post("/api/lab/answers", headers=room.tokens[A],
                                  json={"answers": {"rig_omega0": omega0 * 1.1}}).json()["results"]
    assert wrong[0]["verdict"] == "outside tolerance"  # 10 %: five times the 2 % tolerance


def test_a_slot_survives_a_disconnect_shorter_than_the_grace_and_passes_on_after_it(long_slots: Class) -> None:
    room = long_slots
    for seat in (A, B):
        assert room.live.client.post("/api/rig/queue", headers=room.tokens[seat]).status_code == 200
    room.until((A, B), lambda q: q[A]["position"] == 0, what="seat-01's slot")
    started = room.live.client.post("/api/run/start", headers=room.tokens[A], json={"target": "rig", "duration_s": 30})
    assert started.status_code == 200, started.text
    # seat-01's page goes away for 4 s (away after 3 s, the grace is 6 s): its run is stopped, the rig at rest
    answers = room.until((B,), lambda q: room.queue()["run"].get("phase") not in ("running", None) and q,
                         what="the away seat's run to be stopped", timeout_s=5.5)
    assert answers[B]["position"] == 1
    back = room.queue(A)
    assert back["position"] == 0 and room.queue()["holder"]["seat"] == A  # back within the grace: the slot kept
    record = room.record(A, started.json()["run_id"])
    assert record["voltage_at_end"] == 0.0
    # stopped by the away rule (unless a host stall had faulted it first: then nothing drove the rig either)
    stopped = [e for e in room.queue()["events"] if "seat-01's page went away" in e["what"]]
    assert stopped or record["status"] == "fault", (record["status"], room.queue()["events"])
    # away past the grace: the slot passes on
    room.until((B,), lambda q: q[B]["position"] == 0, what="the slot to pass to seat-02", timeout_s=20)
    assert room.queue(A)["position"] is None
    assert room.queue()["handovers"][-1]["why"].startswith("its page was away longer than the grace")
    room.live.client.delete("/api/rig/queue", headers=room.tokens[B])


def test_any_page_presses_the_rigs_e_stop_and_who_did_is_recorded(long_slots: Class) -> None:
    room = long_slots
    for seat in (A, B):
        assert room.live.client.post("/api/rig/queue", headers=room.tokens[seat]).status_code == 200
    room.until((A, B), lambda q: q[A]["position"] == 0, what="seat-01's slot")
    assert room.live.client.post("/api/run/start", headers=room.tokens[A], json={"target": "rig"}).status_code == 200
    pressed = room.live.client.post("/api/rig/estop", headers=room.tokens[B])  # a waiting seat's page
    assert pressed.status_code == 200 and pressed.json()["by"] == B
    waiting = room.until((A, B), lambda q: q[B]["rig"]["in_service"] is False and q[B], what="the rig out of service")
    assert "e-stop pressed by seat-02" in waiting["rig"]["reason"] and waiting["holder"] is None
    assert room.queue()["estops"][-1]["by"] == B and room.live.lab.state()["phase"] == "fault"
    time.sleep(0.5)
    assert room.poll(B)[B]["holder"] is None  # no slot begins until the instructor resets the rig
    assert room.live.client.post("/api/rig/reset", headers=room.op).status_code == 200
    room.until((A, B), lambda q: q[B]["position"] == 0, what="the next slot after the reset")
    for seat in (A, B):
        room.live.client.delete("/api/rig/queue", headers=room.tokens[seat])


def test_a_rig_that_stops_answering_is_taken_out_of_the_queue(tmp_path: Path) -> None:
    # mute after 400 commands: the first health check (100-200 frames) passes, the run's first second does not
    room = Class(tmp_path, "--mute-after", "400", rig_slot_s=20.0)
    try:
        for seat in (A, B):
            assert room.live.client.post("/api/rig/queue", headers=room.tokens[seat]).status_code == 200
        room.until((A, B), lambda q: q[A]["position"] == 0, what="seat-01's slot")
        started = room.live.client.post("/api/run/start", headers=room.tokens[A],
                                        json={"target": "rig", "duration_s": 15})
        assert started.status_code == 200, started.text
        waiting = room.until((A, B), lambda q: q[B]["rig"]["in_service"] is False and q[B],
                             what="the silent rig out of service", timeout_s=40)
        assert "no frames from the rig" in waiting["rig"]["reason"], waiting["rig"]
        assert room.record(A, started.json()["run_id"])["status"] == "fault"
        instructor = room.queue()
        assert instructor["rig"]["in_service"] is False and instructor["holder"] is None
        listing = room.live.client.get("/api/class", headers=room.op).json()["rig"]  # the instructor's overview
        assert listing["in_service"] is False and "no frames from the rig" in listing["reason"]
        # checked again every 2 s, failing each time: no slot begins on it
        first = instructor["rig"]["health"]
        room.until((A, B), lambda q: room.queue()["rig"]["health"] != first, what="a second check", timeout_s=15)
        assert room.poll(B)[B]["position"] == 1 and room.queue()["holder"] is None
    finally:
        room.close()


@pytest.mark.browser
@pytest.mark.timeout(600)  # a page load on a loaded machine, and a slot's handover
def test_the_seats_page_shows_its_place_in_the_queue_then_its_countdown(long_slots: Class,
                                                                        shared_chromium: Any) -> None:
    from web.browser import chromium_available, chromium_context

    if not chromium_available():
        pytest.skip("the page's script needs /usr/bin/chromium and playwright")
    room = long_slots
    assert room.live.client.post("/api/rig/queue", headers=room.tokens[A]).status_code == 200
    room.until((A,), lambda q: q[A]["position"] == 0, what="seat-01's slot")
    seat = room.seats[C]
    with room.kept(A), chromium_context(browser=shared_chromium) as context:
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.goto(f"{room.live.url}/seat/{C}?token={seat['token']}", timeout=120_000)
        page.get_by_role("button", name="Join the rig's queue").click()
        page.wait_for_function("() => document.getElementById('rig-status').textContent.includes('number 1')",
                               timeout=60_000)
        shown = page.text_content("#rig-status")
        room.live.client.delete("/api/rig/queue", headers=room.tokens[A])  # the holder leaves: C's turn
        try:
            page.wait_for_function(
                "() => document.getElementById('rig-countdown').textContent.startsWith('Your slot')", timeout=60_000)
        except Exception:
            raise AssertionError((page.text_content("#rig-status"), errors)) from None
        first = page.text_content("#rig-countdown")
        page.wait_for_timeout(1500)
        later = page.text_content("#rig-countdown")
    assert not errors
    assert shown is not None and "number 1 in the rig's queue; your turn in about" in shown
    assert first is not None and later is not None and _seconds(later) < _seconds(first)  # it counts down
    assert room.queue()["holder"]["seat"] == C
    room.live.client.delete("/api/rig/queue", headers=room.tokens[C])


def _seconds(text: str) -> float:
    """The seconds a countdown shows ('Your slot: 1 min 2 s left', 'Your slot: 41.0 s left')."""
    words = text.replace("Your slot: ", "").replace(" left", "").split()
    if "min" in words:
        return 60 * float(words[0]) + float(words[2])
    return float(words[0])


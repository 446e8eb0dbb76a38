"""The rig queue's rules on an injected clock: order, slots on time, the grace, the cap, the warnings."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from server.seats.rig_queue import GAP_ESTIMATE_S, QueueRefusedError, RigQueue, warnings_s
from server.settings import Settings


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def queue(clock: Clock, *, slot_s: float = 60.0, grace_s: float = 30.0, cap_s: float = 0.0) -> RigQueue:
    return RigQueue(slot_s=slot_s, grace_s=grace_s, cap_s=cap_s, clock=clock)


def test_seats_hold_the_slot_in_turn_and_a_slot_ends_at_its_time() -> None:
    clock = Clock()
    q = queue(clock)
    assert [q.join("a"), q.join("b"), q.join("c"), q.join("b")] == [1, 2, 3, 2]  # joining again keeps the place
    slot = q.begin("a")
    assert (slot.began_at, slot.ends_at) == (1000.0, 1060.0)
    with pytest.raises(QueueRefusedError):
        q.begin("b")  # one holder at a time
    assert q.status("a")["position"] == 0 and q.status("b")["position"] == 1
    # b waits for what is left of a's slot and one gap; c for a's rest, b's whole slot and two gaps
    clock.now += 20.0
    for seat in "abc":
        q.seen(seat)
    assert q.status("b")["wait_s"] == pytest.approx(40.0 + GAP_ESTIMATE_S)
    assert q.status("c")["wait_s"] == pytest.approx(40.0 + 60.0 + 2 * GAP_ESTIMATE_S)
    assert q.slot_over() is None
    clock.now = 1060.0
    for seat in "abc":
        q.seen(seat)
    assert q.slot_over() == "its time is up"
    ended = q.end()
    assert ended is not None and ended.seat_id == "a" and q.used_s("a") == 60.0
    assert q.next_seat() == "b" and q.status("a")["position"] is None


def test_a_holder_away_shorter_than_the_grace_keeps_its_slot_and_past_it_the_slot_passes_on() -> None:
    clock = Clock()
    q = queue(clock, grace_s=10.0)
    q.join("a")
    q.join("b")
    q.begin("a")
    clock.now += 4.0  # a silent 4 s: away (its rig held at rest), within the grace
    q.seen("b")
    assert q.away("a") and q.slot_over() is None
    q.seen("a")  # back
    assert not q.away("a") and q.holder() is not None and q.holder().seat_id == "a"  # type: ignore[union-attr]
    clock.now += 10.5  # silent past the grace
    q.seen("b")
    assert q.slot_over() == "its page was away longer than the grace (10 s)"
    # a waiting seat silent past the grace leaves the line; one in contact stays
    q.join("c")
    clock.now += 10.5
    q.seen("b")
    assert q.expire() == ["c"] and q.next_seat() == "b"


def test_the_cap_shortens_the_last_slot_and_refuses_a_seat_that_used_its_time() -> None:
    clock = Clock()
    q = queue(clock, slot_s=60.0, cap_s=90.0)
    q.join("a")
    q.begin("a")
    clock.now += 60.0
    q.end()
    q.join("a")
    assert q.begin("a").length_s == 30.0  # what the 90 s cap leaves after one 60 s slot
    clock.now += 30.0
    q.end()
    with pytest.raises(QueueRefusedError, match="used its 90 s of rig time"):
        q.join("a")


def test_leaving_ends_the_slot_and_counts_only_the_time_held() -> None:
    clock = Clock()
    q = queue(clock)
    q.join("a")
    q.begin("a")
    clock.now += 12.5
    left = q.leave("a")
    assert left is not None and left.seat_id == "a" and q.holder() is None and q.used_s("a") == 12.5


def test_the_countdown_warns_at_5_and_1_minutes_scaled_for_short_slots() -> None:
    assert warnings_s(1800.0) == (300.0, 60.0)
    assert warnings_s(600.0) == (300.0, 60.0)
    assert warnings_s(3.0) == (1.5, 0.3)
    clock = Clock()
    q = queue(clock, slot_s=3.0, grace_s=30.0)
    q.join("a")
    q.begin("a")
    shown = []
    for now in (0.0, 1.4, 2.0, 2.8):  # 3.0, 1.6, 1.0 and 0.2 s left
        clock.now = 1000.0 + now
        slot = q.status("a")["slot"]
        assert isinstance(slot, dict)
        shown.append(slot["warning"])
    assert shown == [None, None, "first", "last"]


@pytest.mark.parametrize(("options", "message"), [
    ({"rig_slot_s": 1.0, "seats": 2}, "--rig-slot must be from 3 to 3600 s, got 1.0"),
    ({"rig_slot_s": 5.0, "seats": 2, "rig_grace_s": 0.5}, "--rig-grace must be from 2 to 600 s, got 0.5"),
    ({"rig_slot_s": 5.0, "seats": 2, "rig_cap_s": -1}, "--rig-cap must be from 0 to 36000 s, got -1"),
    ({"rig_slot_s": 5.0}, "give --seats N"),
    ({"rig_slot_s": 5.0, "seats": 2, "backend": "sim"}, "driven through the UDP bridge"),
    ({"rig_slot_s": 60.0, "seats": 2, "rig_cap_s": 30}, "shorter than one slot"),
])
def test_bad_rig_options_are_refused_naming_the_allowed_range(options: dict[str, object], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        Settings(**options)  # type: ignore[arg-type]


def test_a_class_rig_is_driven_through_the_bridge() -> None:
    assert Settings(rig_slot_s=5.0, seats=2).backend == "udp"

"""The class's rig queue: who holds the rig's slot, when it ends, and who comes next (policy only).

Seats join in order; the seat at the head holds the slot once :meth:`RigQueue.begin` is called
(the desk calls it after the reset gap and the rig's health check), and the slot ends at its
``ends_at`` whatever the seat does. Time is the injected ``clock`` (s, monotonic), so the rules
are tested without waiting. A seat is *in contact* while requests bearing its secret arrive
(:meth:`RigQueue.seen`; its page polls ``GET /api/rig/queue`` every second); silent for
:attr:`RigQueue.away_s` it is *away* (its slot's rig is held at rest), silent for ``grace_s`` it
leaves the queue and its slot passes on. Each seat's rig time is summed over the class and capped
at ``cap_s`` (0: no cap); a slot is never longer than what the cap leaves the seat.

Nothing here drives the rig: :mod:`server.seats.rig_desk` does, on what this says.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

#: a seat silent this long [s] is away (its rig held at rest): three of its page's one-second polls
AWAY_S = 3.0
#: the reset gap's expected length [s] (a handover: run stopped, arm to rest, health): for the wait estimate
GAP_ESTIMATE_S = 1.0


class QueueRefusedError(Exception):
    """A request the queue refuses; ``message`` says why and what to do."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


@dataclass
class Slot:
    """The slot a seat holds: from ``began_at`` to ``ends_at`` (clock seconds)."""

    seat_id: str
    began_at: float
    ends_at: float

    @property
    def length_s(self) -> float:
        return self.ends_at - self.began_at


def warnings_s(slot_s: float) -> tuple[float, float]:
    """When a slot's countdown warns [s before its end]: at 5 and 1 minutes, scaled for short slots (a
    slot under 10 minutes warns at half and a tenth of its length: a 3 s slot at 1.5 and 0.3 s)."""
    return min(300.0, slot_s / 2), min(60.0, slot_s / 10)


class RigQueue:
    """One rig's queue. Thread-safe (request threads and the desk's thread call it)."""

    def __init__(self, *, slot_s: float, grace_s: float, cap_s: float = 0.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.slot_s, self.grace_s, self.cap_s = slot_s, grace_s, cap_s
        self.away_s = min(AWAY_S, grace_s / 2)
        self.clock = clock
        self._lock = threading.Lock()
        self._waiting: list[str] = []  # in order; the holder is not in it
        self._slot: Slot | None = None
        self._seen: dict[str, float] = {}
        self._used: dict[str, float] = {}  # rig time of ended slots [s], per seat

    # ---- a seat's requests ----
    def join(self, seat_id: str) -> int:
        """Queue ``seat_id`` (no change if it is queued or holds the slot); returns its position (0 = holds)."""
        with self._lock:
            now = self.clock()
            self._seen[seat_id] = now
            if self._slot is not None and self._slot.seat_id == seat_id:
                return 0
            if seat_id not in self._waiting:
                left = self._left_locked(seat_id, now)
                if left is not None and left <= 0:
                    raise QueueRefusedError(f"{seat_id} has used its {self.cap_s:g} s of rig time for this class")
                self._waiting.append(seat_id)
            return self._waiting.index(seat_id) + 1

    def leave(self, seat_id: str) -> Slot | None:
        """Take ``seat_id`` out of the queue; returns its slot if it held one (the slot ends now)."""
        with self._lock:
            if seat_id in self._waiting:
                self._waiting.remove(seat_id)
            if self._slot is not None and self._slot.seat_id == seat_id:
                return self._end_locked(self.clock())
            return None

    def seen(self, seat_id: str) -> None:
        """A request with ``seat_id``'s secret arrived: it is in contact."""
        with self._lock:
            self._seen[seat_id] = self.clock()

    # ---- the desk ----
    def holder(self) -> Slot | None:
        with self._lock:
            return self._slot

    def next_seat(self) -> str | None:
        """The seat whose slot begins next (the head of the waiting line), or None."""
        with self._lock:
            return self._waiting[0] if self._waiting else None

    def begin(self, seat_id: str) -> Slot:
        """The slot of ``seat_id`` (the head of the line) begins now; as long as the cap leaves it."""
        with self._lock:
            if self._slot is not None:
                raise QueueRefusedError(f"{self._slot.seat_id} holds the slot")
            if not self._waiting or self._waiting[0] != seat_id:
                raise QueueRefusedError(f"{seat_id} is not at the head of the queue")
            now = self.clock()
            left = self._left_locked(seat_id, now)
            length = self.slot_s if left is None else min(self.slot_s, left)
            self._waiting.pop(0)
            self._slot = Slot(seat_id, now, now + length)
            return self._slot

    def end(self) -> Slot | None:
        """End the slot now (on time, or early: a fault, the seat left); returns it."""
        with self._lock:
            return self._end_locked(self.clock())

    def away(self, seat_id: str) -> bool:
        """No request of ``seat_id`` for :attr:`away_s`: its slot's rig is held at rest."""
        with self._lock:
            return self.clock() - self._seen.get(seat_id, -1e18) > self.away_s

    def expire(self) -> list[str]:
        """Waiting seats silent past the grace leave the queue; returns them (the holder's case is
        :meth:`slot_over`'s)."""
        with self._lock:
            now = self.clock()
            gone = [s for s in self._waiting if now - self._seen.get(s, -1e18) > self.grace_s]
            self._waiting = [s for s in self._waiting if s not in gone]
            return gone

    def slot_over(self) -> str | None:
        """Why the holder's slot is over now (its time is up, or it has been silent past the grace), else None."""
        with self._lock:
            slot, now = self._slot, self.clock()
            if slot is None:
                return None
            if now >= slot.ends_at:
                return "its time is up"
            if now - self._seen.get(slot.seat_id, -1e18) > self.grace_s:
                return f"its page was away longer than the grace ({self.grace_s:g} s)"
            return None

    # ---- what a page shows ----
    def used_s(self, seat_id: str) -> float:
        with self._lock:
            return self._used_locked(seat_id, self.clock())

    def status(self, seat_id: str, *, gap_s: float = GAP_ESTIMATE_S) -> dict[str, object]:
        """Where ``seat_id`` stands: ``position`` (0 holds the slot, 1 is next; None not queued),
        ``wait_s`` (the estimated wait for its slot), its slot's countdown, its rig time used and left."""
        with self._lock:
            now = self.clock()
            slot = self._slot
            out: dict[str, object] = {"position": None, "wait_s": None, "slot": None,
                                      "used_s": self._used_locked(seat_id, now), "cap_s": self.cap_s or None}
            if slot is not None and slot.seat_id == seat_id:
                first, last = warnings_s(slot.length_s)
                left = max(0.0, slot.ends_at - now)
                out.update(position=0, wait_s=0.0, slot={
                    "ends_in_s": left, "length_s": slot.length_s, "warnings_s": [first, last],
                    "warning": "last" if left <= last else "first" if left <= first else None})
            elif seat_id in self._waiting:
                index = self._waiting.index(seat_id)
                wait = (max(0.0, slot.ends_at - now) + gap_s) if slot is not None else gap_s
                for ahead in self._waiting[:index]:
                    theirs = self._left_locked(ahead, now)
                    wait += (self.slot_s if theirs is None else min(self.slot_s, theirs)) + gap_s
                out.update(position=index + 1, wait_s=wait)
            return out

    def lineup(self) -> list[dict[str, object]]:
        """The whole queue for the instructor: the holder first, then the line in order."""
        with self._lock:
            now = self.clock()
            seats = ([self._slot.seat_id] if self._slot is not None else []) + list(self._waiting)
            return [{"seat": s, "holds": self._slot is not None and s == self._slot.seat_id,
                     "silent_s": now - self._seen[s] if s in self._seen else None,
                     "used_s": self._used_locked(s, now)} for s in seats]

    # ---- inside the lock ----
    def _end_locked(self, now: float) -> Slot | None:
        slot, self._slot = self._slot, None
        if slot is not None:
            self._used[slot.seat_id] = self._used.get(slot.seat_id, 0.0) + max(0.0, min(now, slot.ends_at)
                                                                                 - slot.began_at)
        return slot

    def _used_locked(self, seat_id: str, now: float) -> float:
        used = self._used.get(seat_id, 0.0)
        slot = self._slot
        if slot is not None and slot.seat_id == seat_id:
            used += max(0.0, min(now, slot.ends_at) - slot.began_at)
        return used

    def _left_locked(self, seat_id: str, now: float) -> float | None:
        """Rig time the cap leaves ``seat_id`` [s]; None without a cap."""
        return None if not self.cap_s else self.cap_s - self._used_locked(seat_id, now)

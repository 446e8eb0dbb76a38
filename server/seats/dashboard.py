"""A class on the viser dashboard: each seat's dashboard source, and the class as web/seats.py reads it.

:class:`SeatDashboardSource` is :class:`~server.dashboard_source.LabDashboardSource` on a
:class:`~server.seats.SeatLab`: what it shows leaves the hidden tip mass out (no ``plant.tip_mass``
in the parameters, no true omega0, no fixed-omega0 comparison, which would be simulated with the
hidden mass), a start never sends a tip mass, and the e-stop goes to the seat's own arm on a thread
of its own (a seat's e-stop waits for the loop's answer: ``send`` must not).
:class:`ClassDirectory` is the :class:`web.seats.SeatDirectory` the dashboard is given.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any, cast

from flexarm_core import config_to_nested
from server.dashboard_source import LabDashboardSource
from server.lab import LabService
from server.seats.classroom import Classroom
from server.seats.seat import SeatLab
from server.seats.seat import _hidden_params as hidden_params
from web.seats import SeatRow
from web.source import Command, FloatArray, Snapshot

log = logging.getLogger(__name__)


class SeatDashboardSource(LabDashboardSource):
    """:class:`web.source.DashboardSource` for one seat: the seat's arm, nothing of its truth."""

    def __init__(self, seat: SeatLab) -> None:
        self.seat = seat
        super().__init__(cast(LabService, seat))  # it reads of a seat only what a SeatLab answers as a lab does

    def snapshot(self) -> Snapshot:
        snap = super().snapshot()
        running = snap["phase"] == "running"
        snap["params"] = hidden_params(self.seat.run_config) if running else self.seat.params()
        snap["omega0_true"] = None  # the seat's record has none either (a real arm's has none)
        snap["known_omega0"] = None  # seats are not replayed with omega0 known
        return snap

    def comparison(self) -> dict[str, FloatArray] | None:
        return None  # it would be simulated with the seat's hidden tip mass

    def send(self, command: Command) -> None:
        if command["type"] == "estop":
            log.warning("emergency stop of %s from its dashboard by %s", self.seat.id,
                        command.get("by", "an unnamed session"))
            threading.Thread(target=self._estop, name=f"estop-{self.seat.id}", daemon=True).start()
            return
        super().send(command)

    def _estop(self) -> None:
        result = self.seat.estop()
        self.last_error = None if result.driven else f"estop: {result.message}"

    def _apply(self, command: Command) -> None:
        seat, kind = self.seat, command["type"]
        if kind == "start":
            full = config_to_nested(seat.config)
            for group, values in (command.get("params") or {}).items():  # type: ignore[attr-defined]
                full.setdefault(group, {}).update(values)
            full.get("plant", {}).pop("tip_mass", None)  # the seat's hidden one is used
            full.get("run", {}).pop("sample_time", None)  # the class's
            scenario = command.get("scenario")
            seat.start_run(scenario=str(scenario) if scenario else None, params=full,
                           mode=str(command.get("mode", "realtime")))
        elif kind == "payload":
            seat.command("payload", tip_mass_kg=float(command["tip_mass"]))  # type: ignore[typeddict-item]
        elif kind == "set_params":
            seat.patch(command["params"])  # type: ignore[typeddict-item]
        elif kind == "select_scenario":
            seat.param_store.select_scenario(str(command["scenario"]))  # type: ignore[typeddict-item]
        elif kind in ("stop", "reset", "reidentify"):
            seat.command(kind)


class ClassDirectory:
    """:class:`web.seats.SeatDirectory` of a :class:`Classroom`; a seat's source is made when a
    browser first opens the seat (and kept: its buffer carries the run's samples from then on)."""

    def __init__(self, classroom: Classroom, rig_status: Callable[[], dict[str, Any]] | None = None,
                 seat_rig: Callable[[str], dict[str, Any]] | None = None) -> None:
        self.classroom = classroom
        self.rig_status = rig_status  # the rig desk's whole-queue status (RigDesk.status(None)); None: no rig
        self.seat_rig = seat_rig  # a seat's place (RigDesk.status(seat), the seat noted in contact)
        self._sources: dict[str, SeatDashboardSource] = {}
        self._lock = threading.Lock()

    def seat_of(self, secret: str) -> tuple[str, Any] | None:
        seat = self.classroom.seat_of_token(secret)
        if seat is None:
            return None
        with self._lock:
            if seat.id not in self._sources:
                self._sources[seat.id] = SeatDashboardSource(seat)
            return seat.id, self._sources[seat.id]

    def rows(self) -> list[SeatRow]:
        listing = self.classroom.listing("http://overview")["seats"]  # no URL of it is shown
        return [{"id": s["id"], "student": s["student"], "state": s["state"],
                 "omega0_estimate": s["omega0_estimate"], "true_omega0": s["true_omega0"],
                 "tracking_error": s["tracking_error"], "secret": s["token"]} for s in listing]

    def rig_line(self) -> str | None:
        return None if self.rig_status is None else rig_line(self.rig_status())

    def rig_of(self, seat_id: str) -> str | None:
        return None if self.seat_rig is None else seat_rig_line(self.seat_rig(seat_id))

    def close(self) -> None:
        with self._lock:
            sources, self._sources = list(self._sources.values()), {}
        for source in sources:
            source.close()


def rig_line(status: dict[str, Any]) -> str:
    """The instructor's line for the rig desk's ``status`` (``GET /api/rig/queue``): out of service and why,
    or who holds it for how long, and how many seats wait."""
    rig, holder = status["rig"], status.get("holder")
    waiting = sum(1 for entry in status.get("queue", []) if not entry.get("holds"))
    if not rig["in_service"]:
        return f"OUT OF SERVICE: {rig['reason'] or 'checking'}; {waiting} waiting, no slot starts until it passes"
    if rig.get("handover"):
        return f"handing over (arm to rest, health check); {waiting} waiting"
    if holder is None:
        return f"in service, free; {waiting} waiting"
    who = holder["seat"] + (f" ({holder['student']})" if holder.get("student") else "")
    left = holder["ends_in_s"]
    return f"in service, held by {who} for {int(left // 60)}:{int(left % 60):02d} more; {waiting} waiting"


def _clock(seconds: float) -> str:
    return f"{int(seconds // 60)}:{int(seconds % 60):02d}"


def seat_rig_line(status: dict[str, Any]) -> str:
    """A seat's line for the rig desk's ``status(seat)``: its slot's countdown with the warnings, its place
    in line and estimated wait, or why the rig is out of service."""
    rig, slot, position = status["rig"], status.get("slot"), status.get("position")
    if slot is not None:
        warning = {"first": "  (ending soon)", "last": "  (LAST MINUTE: save your run)"}.get(slot.get("warning"), "")
        return f"your slot: {_clock(slot['ends_in_s'])} left{warning}"
    out = "" if rig["in_service"] else f"out of service ({rig['reason'] or 'checking'}); "
    if position is None:
        return out + "not in line (join from your seat's page or POST /api/rig/queue)"
    return out + f"number {position} in line, about {_clock(status['wait_s'] or 0.0)} to wait"

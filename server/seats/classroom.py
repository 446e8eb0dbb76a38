"""A class of sandbox seats: their hidden tip masses, their secrets, and the instructor's actions.

The tip masses are drawn once per class, seat by seat, from :data:`SEAT_MASS_RANGE_KG` with a numpy
Generator seeded by the class seed and the seat's index (``default_rng([class_seed, index])``):
the same seed gives the same masses on every start, whatever the number of seats. The secrets are
new at every start (``secrets.token_urlsafe``): a seat's secret is the only way to reach it.

The :class:`Classroom` is the engine's :class:`~server.rt.engine.SeatHooks`: the pump hands it the
seats' samples (split by seat and run serial) before their events, as for the ordinary arm.
"""

from __future__ import annotations

import hmac
import secrets
from typing import Any
from urllib.parse import quote

import numpy as np

from flexarm_core import PARAM_SPECS
from flexarm_core.config.params import omega0_from_tip_mass
from flexarm_core.control.plan import PlanCache
from server.rt.engine import Engine, EngineError
from server.rt.seat_shared import BankSlot, SeatBlocks, SeatSlot
from server.seats.lab import LabBook
from server.seats.seat import SeatLab
from server.settings import Settings

#: the class's tip masses [kg]: omega0 from 20.7 to 10.3 rad/s with the default link, a band the
#: default controller identifies and holds from its 9 rad/s guess (checked seat by seat in the tests)
SEAT_MASS_RANGE_KG = (0.015, 0.06)
TOKEN_BYTES = 24  # secrets.token_urlsafe(24): 32 characters, 192 bits


def seat_masses(class_seed: int, seats: int, *, low: float = SEAT_MASS_RANGE_KG[0],
                high: float = SEAT_MASS_RANGE_KG[1]) -> list[float]:
    """The hidden tip mass [kg] of each of ``seats`` seats of the class ``class_seed``."""
    spec = PARAM_SPECS["plant.tip_mass"]
    assert spec.low is not None and spec.high is not None
    if not spec.low <= low < high <= spec.high:
        raise ValueError(f"the class's mass range must lie in [{spec.low:g}, {spec.high:g}] kg, "
                         f"got [{low:g}, {high:g}]")
    return [float(np.random.default_rng([class_seed, index]).uniform(low, high)) for index in range(seats)]


def seat_id(index: int) -> str:
    return f"seat-{index + 1:02d}"


class Classroom:
    """The seats of one server (``Settings.seats``), attached to its loop's engine."""

    def __init__(self, settings: Settings, engine: Engine) -> None:
        self.settings = settings
        self.engine = engine
        plans = PlanCache()  # one for the class: the seats share their arm's design, bar the hidden mass
        self.seats = [SeatLab(index=i, seat_id=seat_id(i), token=secrets.token_urlsafe(TOKEN_BYTES),
                              tip_mass_kg=mass, settings=settings, engine=engine, plans=plans)
                      for i, mass in enumerate(seat_masses(settings.class_seed, settings.seats))]
        self._by_id = {seat.id: seat for seat in self.seats}
        self.lab = LabBook(settings.data_dir)  # the seats' answers to the lab (server.seats.lab)
        for seat in self.seats:
            seat.store.mark_interrupted()  # runs a server that died left "running"
        self.rows_lost = 0
        self._blocks: SeatBlocks | None = None
        self._ring_pos = 0
        engine.seat_hooks = self

    # ---- who is asking ----
    def seat_of_token(self, candidate: str) -> SeatLab | None:
        """The seat whose secret ``candidate`` is, or None; every secret is compared (constant time)."""
        given = candidate.encode("utf-8", "surrogateescape")
        found = None
        for seat in self.seats:
            if hmac.compare_digest(given, seat.token.encode()):
                found = seat
        return found

    def seat(self, seat_id: str) -> SeatLab:
        """The seat named ``seat_id``; KeyError names the seats there are."""
        try:
            return self._by_id[seat_id]
        except KeyError:
            raise KeyError(f"no seat {seat_id!r}: seats are {self.seats[0].id} to {self.seats[-1].id}") from None

    # ---- the engine's hooks (pump thread) ----
    def drain(self, blocks: SeatBlocks) -> None:
        if blocks is not self._blocks:  # a new loop process: its ring starts at row 0
            self._blocks, self._ring_pos = blocks, 0
        rows, self._ring_pos, lost = blocks.rows_since(self._ring_pos)
        self.rows_lost += lost
        if rows.shape[0] == 0:
            return
        keys = rows[:, 0] * 1e9 + rows[:, 1]  # seat, then serial: both small integers
        for key in np.unique(keys):
            mine = rows[keys == key]
            self.seats[int(mine[0, 0])].on_rows(int(mine[0, 1]), mine[:, 2:])

    def on_event(self, event: Any) -> None:
        self.seats[event.seat].on_event(event.event)

    def on_loop_died(self, reason: str) -> None:
        for seat in self.seats:
            seat.on_loop_died(reason)

    def close(self) -> None:
        """The server stops: any seat record still open closes as interrupted."""
        for seat in self.seats:
            seat.recorder.close_all("interrupted", "the server stopped")

    # ---- the instructor ----
    def listing(self, base_url: str, *, dashboard_url: str | None = None) -> dict[str, Any]:
        """``GET /api/class``: every seat with its secret, its state, and its truth (instructor only).
        A seat's ``url`` is its live view on the dashboard at ``dashboard_url`` (``http://host:port/``;
        None: no dashboard runs), else its plain page, which ``page_url`` always names."""
        blocks = self.engine.seat_blocks
        table = blocks.read_status() if blocks is not None and self.engine.alive else None
        out = []
        for seat in self.seats:
            state = seat.state_model()
            plant = seat.param_store.run_config.plant
            running = state.phase == "running"
            true_omega0 = seat.true_omega0 if running and seat.true_omega0 is not None else omega0_from_tip_mass(
                seat.tip_mass_kg, stiffness=plant.stiffness, length=plant.length)
            row = table[seat.index] if table is not None else None
            out.append({
                "id": seat.id, "token": seat.token, "student": seat.student,
                "url": seat_url(base_url, seat) if dashboard_url is None else seat_view_url(dashboard_url, seat),
                "page_url": seat_url(base_url, seat),
                "state": state.phase, "run_id": state.run_id, "omega0_estimate": state.omega0_estimate,
                "true_omega0": true_omega0, "tip_mass": seat.tip_mass_kg,
                "tracking_error": _error(state.theta_t, state.theta_t_ref),
                "missed_periods": int(row[SeatSlot.MISSED]) if row is not None else None,
                "lab": self.lab.summary(seat),
            })
        return {"seats": out, "class_seed": self.settings.class_seed, "loop": self.bank_figures(table)}

    def bank_figures(self, table: np.ndarray | None = None) -> dict[str, Any] | None:
        """What the seats cost the seat process since it started: steps, mean step [µs], short passes, periods
        skipped, samples caught up late, and the most a seat fell behind the clock [ms]."""
        if table is None:
            blocks = self.engine.seat_blocks
            if blocks is None:
                return None
            table = blocks.read_status()
        bank = table[-1]
        steps = int(bank[BankSlot.SEAT_STEPS])
        return {"seat_steps": steps, "seat_step_us": bank[BankSlot.SEAT_STEP_NS] / steps * 1e-3 if steps else None,
                "short_periods": int(bank[BankSlot.SHORT_PERIODS]), "missed_periods": int(bank[BankSlot.MISSED]),
                "late_steps": int(bank[BankSlot.LATE_STEPS]), "lag_max_ms": bank[BankSlot.LAG_MAX_US] * 1e-3,
                "rows_lost": self.rows_lost}

    def stop_all(self) -> list[str]:
        """Stop every running seat; returns the ids of those stopped."""
        stopped = []
        for seat in self.seats:
            if seat.view().phase == "running":
                try:
                    seat.command("stop")
                except EngineError as exc:
                    if exc.kind != "conflict":  # it ended on its own meanwhile: nothing to stop
                        raise
                else:
                    stopped.append(seat.id)
        return stopped

    def reset_seat(self, seat: SeatLab) -> None:
        """Stop the seat's run if one is going, then back to idle (clears a fault)."""
        if seat.view().phase == "running":
            try:
                seat.command("stop")
            except EngineError as exc:
                if exc.kind != "conflict":
                    raise
        seat.command("reset")


def seat_url(base_url: str, seat: SeatLab) -> str:
    """Where a student opens the seat: its page on this server, the secret in the query."""
    return f"{base_url.rstrip('/')}/seat/{seat.id}?token={seat.token}"


def seat_view_url(dashboard_url: str, seat: SeatLab) -> str:
    """The seat's live view on the dashboard (web/seats.py): its secret in the path."""
    return f"{dashboard_url.rstrip('/')}/seat/{quote(seat.token, safe='')}"


def _error(theta_t: float | None, ref: float | None) -> float | None:
    return None if theta_t is None or ref is None else theta_t - ref

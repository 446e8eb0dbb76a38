"""Loop supervision: the engine, the lifecycle lock, and the phase every request decides on.

Every decision (may this start? is this reset a restart?) is taken on :meth:`view`: one
consistent read of what the loop published (phase with the serial of its run), or
``fault`` with the reason when the loop process is gone. The loop applies the same
:func:`flexarm_core.run.lifecycle.transition`, so what a request is told matches what the next
one will be allowed to do.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from flexarm_core.run.lifecycle import LifeCommand, Refusal, transition
from flexarm_core.run.lifecycle import Phase as LifePhase
from server.rt import messages as m
from server.rt.engine import (
    DiedCallback,
    EndedCallback,
    Engine,
    EngineError,
    EstopAnswer,
    EstopTicket,
    InfoCallback,
    RowsCallback,
)
from server.rt.shared import PHASE_NAMES, PhaseCode

ESTOP_ACK_TIMEOUT_S = 2.0  # the loop answers at its next period; this only bounds a hung loop
#: how often a waiting e-stop looks at the loop's answer [s]: a tenth of the shortest period
ESTOP_POLL_S = 2e-4
DRIVEN_MESSAGE = "0 V written, run recorded as fault"
UNDRIVEN_MESSAGE = "no backend open: the arm is not driven (0 V); the loop latched fault"


@dataclass(frozen=True)
class LoopView:
    """One moment of the loop: alive, the phase, the serial of the run it belongs to, a fault reason."""

    alive: bool
    phase: LifePhase
    serial: int
    reason: str
    status: dict[str, float] | None  # the status block, None before the first loop started


@dataclass(frozen=True)
class EstopResult:
    """What an emergency stop did: ``driven`` False when no backend was open (nothing to zero)."""

    driven: bool
    message: str
    t: float | None
    #: seconds from the request being written to the loop writing 0 V (None: no loop to ask)
    time_to_zero_s: float | None = None
    #: the loop's monotonic clock [s] when it wrote the 0 V (one clock for every process here)
    zero_at: float | None = None


def _result(answer: EstopAnswer) -> EstopResult:
    return EstopResult(answer.driven, DRIVEN_MESSAGE if answer.driven else UNDRIVEN_MESSAGE, answer.t,
                       time_to_zero_s=max(0.0, answer.zero_at - answer.requested_at), zero_at=answer.zero_at)


class LoopSupervisor:
    """Owns the :class:`Engine` and serializes the decisions that start or replace things."""

    def __init__(self, spec: m.LoopSpec, *, on_rows: RowsCallback, on_run_ended: EndedCallback,
                 on_info: InfoCallback, on_died: DiedCallback) -> None:
        self.engine = Engine(spec, on_rows=on_rows, on_run_ended=on_run_ended, on_info=on_info,
                             on_loop_died=on_died)
        #: held by a start from its decision to the loop's answer, and by a reset; never by an
        #: e-stop, a stop or a PATCH (the loop orders those itself)
        self.lock = threading.Lock()

    def view(self) -> LoopView:
        engine = self.engine
        alive = engine.alive
        status = engine.status() if hasattr(engine, "blocks") else None
        serial = int(status["serial"]) if status is not None else 0
        if not alive:
            return LoopView(False, "fault", serial, engine.unavailable_reason(), status)
        assert status is not None
        phase = PHASE_NAMES[PhaseCode(int(status["phase"]))]
        return LoopView(True, phase, serial, engine.blocks.reason() if phase == "fault" else "", status)

    def admit(self, command: LifeCommand) -> LoopView:
        """The current view if ``command`` is allowed in it; else EngineError (503 dead, 409 refused)."""
        view = self.view()
        if not view.alive:
            raise EngineError(view.reason, "unavailable")
        step = transition(view.phase, command)
        if isinstance(step, Refusal):
            raise EngineError(step.reason, "conflict")
        return view

    def reset(self) -> m.Ack:
        """Back to idle; a dead loop is restarted first (once, however many resets race)."""
        with self.lock:
            if not self.engine.alive:
                self.engine.restart()
            return self.engine.request(lambda req: m.Reset(req))

    def _no_loop(self) -> EstopResult:
        return EstopResult(False, f"{self.engine.unavailable_reason()}: no backend is open, "
                           "the arm is not driven (0 V)", None)

    def _late(self) -> EngineError:
        return EngineError(f"the loop did not answer the e-stop within {ESTOP_ACK_TIMEOUT_S:g} s", "unavailable")

    def estop(self) -> EstopResult:
        """0 V now, in any phase, without waiting for any other request; returns once the loop
        has written it (the control block: :meth:`Engine.estop_request`)."""
        ticket = self.engine.estop_request()
        if ticket is None:
            return self._no_loop()
        deadline = time.monotonic() + ESTOP_ACK_TIMEOUT_S
        while (answer := self.engine.estop_answer(ticket)) is None:
            if time.monotonic() > deadline:
                raise self._late()
            time.sleep(ESTOP_POLL_S)
        return _result(answer)

    def estop_request(self) -> EstopTicket | None:
        """Write the e-stop request now (None: no loop process); await :meth:`estop_answered`."""
        return self.engine.estop_request()

    async def estop_answered(self, ticket: EstopTicket) -> EstopResult:
        """:meth:`estop` for an event loop: the request is already written, this only waits for the
        loop's answer in short sleeps (no thread, no lock)."""
        deadline = time.monotonic() + ESTOP_ACK_TIMEOUT_S
        while (answer := self.engine.estop_answer(ticket)) is None:
            if time.monotonic() > deadline:
                raise self._late()
            await asyncio.sleep(ESTOP_POLL_S)
        return _result(answer)

    def estop_nowait(self, on_done: Callable[[EstopResult], None] | None = None) -> bool:
        """Write an e-stop request for the loop's next period and return at once (the dashboard's
        path); ``on_done`` is called from the pump with the loop's answer."""
        def answered(answer: EstopAnswer) -> None:
            if on_done is not None:
                on_done(_result(answer))

        return self.engine.estop_request(answered) is not None

"""The run lifecycle as one pure table: which command is allowed in which phase, and what it does.

The loop process, the server, the dashboard's control enabling and the dashboard's fake
source all ask :func:`transition` instead of writing the rules again. It lives in
``flexarm_core`` because that is the one package both ``server/`` and ``web/`` import, and it
needs nothing but the standard library (no numpy, no process or web machinery), so
importing it costs the loop process and a browser-side tool nothing.

Phases: ``idle`` (no run since the last reset), ``running``, ``stopped`` (the last run ended:
finished or stopped by the operator), ``fault`` (latched: a watchdog trip, an emergency stop
or a dead loop process; only ``reset`` leaves it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Phase = Literal["idle", "running", "stopped", "fault"]
PHASES: tuple[Phase, ...] = ("idle", "running", "stopped", "fault")

#: Operator commands, then what the loop or the server reports on its own
#: (``finish``: the run reached its duration; ``fault``: the watchdog or the backend
#: tripped; ``died``: the loop process is gone; ``shutdown``: the server is stopping).
LifeCommand = Literal["start", "stop", "estop", "reset", "payload", "reidentify", "params",
                      "scenario", "finish", "fault", "died", "shutdown"]
OPERATOR_COMMANDS: tuple[LifeCommand, ...] = ("start", "stop", "estop", "reset", "payload",
                                              "reidentify", "params", "scenario")

#: What a transition asks its executor to do. ``open_run``: open the backend and a session;
#: ``zero_volts``: write 0 V now if a backend is open; ``close_run``: end the live run and
#: close its record with :attr:`Step.closes_as`; ``to_run``: apply parameters / a payload /
#: a re-identification to the live run; ``to_defaults``: change what the next run starts with.
Effect = Literal["open_run", "zero_volts", "close_run", "to_run", "to_defaults"]


@dataclass(frozen=True)
class Step:
    """An allowed transition: the phase after it, the effects in order, and for a run that
    ends, the status its record closes with (finished, stopped, fault, failed)."""

    phase: Phase
    effects: tuple[Effect, ...] = ()
    closes_as: str | None = None

    def does_nothing(self, before: Phase) -> bool:
        """True for an accepted no-op (e.g. ``reset`` while idle): nothing to offer in a GUI."""
        return self.phase == before and not self.effects


@dataclass(frozen=True)
class Refusal:
    """A command not allowed in ``phase``; ``reason`` is the sentence an API answer carries."""

    command: LifeCommand
    phase: Phase
    reason: str


NO_RUN = "no run in progress"
IN_PROGRESS = "a run is already in progress; stop it first"
IN_FAULT = "the loop is in fault; POST /api/run/reset first"


def transition(phase: Phase, command: LifeCommand) -> Step | Refusal:
    """The lifecycle rule for ``command`` in ``phase``.

    An emergency stop is accepted in every phase and latches ``fault`` (0 V; a live run is
    recorded as ``fault``); only ``reset`` clears a fault. Parameters and a scenario may be
    changed in every phase: while running they reach the run (``to_run``; whether they also
    become the defaults is the caller's scope, see ``docs/server.md``), otherwise the defaults.
    """
    running = phase == "running"
    if command == "estop":
        return Step("fault", ("zero_volts", "close_run") if running else ("zero_volts",),
                    "fault" if running else None)
    if command == "died":  # nothing is driven any more; a live record closes as failed
        return Step("fault", ("close_run",) if running else (), "failed" if running else None)
    if command == "shutdown":
        return Step("stopped", ("zero_volts", "close_run"), "stopped") if running else Step(phase)
    if command == "params":
        return Step(phase, ("to_run",) if running else ("to_defaults",))
    if command == "start":
        if running:
            return Refusal(command, phase, IN_PROGRESS)
        if phase == "fault":
            return Refusal(command, phase, IN_FAULT)
        return Step("running", ("open_run",))
    if command == "reset":
        if running:
            return Refusal(command, phase, "a run is in progress; stop it (or e-stop) before a reset")
        return Step("idle")
    if command == "scenario":
        if running:
            return Refusal(command, phase, "a run is in progress; a scenario applies to the next run, "
                                           "select it after this one ends")
        return Step(phase, ("to_defaults",))
    # the rest act on a live run only
    if not running:
        return Refusal(command, phase, NO_RUN)
    if command == "stop":
        return Step("stopped", ("zero_volts", "close_run"), "stopped")
    if command == "finish":
        return Step("stopped", ("zero_volts", "close_run"), "finished")
    if command == "fault":
        return Step("fault", ("zero_volts", "close_run"), "fault")
    return Step("running", ("to_run",))  # payload, reidentify


def allowed(phase: Phase, command: LifeCommand) -> bool:
    """True when ``command`` is accepted in ``phase`` and does something there (GUI enabling)."""
    step = transition(phase, command)
    return isinstance(step, Step) and not step.does_nothing(phase)

"""The lifecycle table's invariants (flexarm_core.run.lifecycle), over every phase and command."""

from __future__ import annotations

import itertools

import pytest

from flexarm_core.run.lifecycle import PHASES, LifeCommand, Refusal, Step, transition

COMMANDS: tuple[LifeCommand, ...] = ("start", "stop", "estop", "reset", "payload", "reidentify", "params",
                                     "scenario", "finish", "fault", "died", "shutdown")


@pytest.mark.parametrize("phase", PHASES)
def test_estop_is_always_accepted_and_latches_fault(phase: str) -> None:
    step = transition(phase, "estop")  # type: ignore[arg-type]
    assert isinstance(step, Step) and step.phase == "fault" and "zero_volts" in step.effects


@pytest.mark.parametrize(("phase", "command"), list(itertools.product(PHASES, COMMANDS)))
def test_only_reset_leaves_fault_and_every_refusal_says_why(phase: str, command: LifeCommand) -> None:
    step = transition(phase, command)  # type: ignore[arg-type]
    if isinstance(step, Refusal):
        assert step.reason and step.phase == phase and step.command == command
        return
    if phase == "fault" and command != "reset":
        assert step.phase == "fault"
    # a run is closed exactly when it was running, and then with a status for its record
    assert ("close_run" in step.effects) == (phase == "running" and step.phase != "running")
    assert (step.closes_as is not None) == ("close_run" in step.effects)
    if step.phase == "running" and phase != "running":
        assert step.effects == ("open_run",)


def test_the_run_commands_need_a_run() -> None:
    for phase, command in itertools.product(("idle", "stopped", "fault"), ("stop", "payload", "reidentify")):
        assert isinstance(transition(phase, command), Refusal)  # type: ignore[arg-type]
    assert isinstance(transition("running", "start"), Refusal)
    assert isinstance(transition("fault", "start"), Refusal)
    assert transition("running", "died") == Step("fault", ("close_run",), "failed")

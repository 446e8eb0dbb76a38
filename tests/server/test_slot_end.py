"""A run with a wall-clock end (a class's rig slot, messages.Start.end_by) is stopped by the loop itself."""

from __future__ import annotations

import queue
import time

from flexarm_core import Config, apply_overrides
from server.rt import messages as m
from server.rt.loop import ControlLoop
from server.rt.shared import PhaseCode, SharedBlocks


def _loop() -> ControlLoop:
    return ControlLoop(m.LoopSpec(rt_priority=0), SharedBlocks.create(), queue.Queue())


def test_the_loop_stops_a_run_at_its_end_by_whatever_its_samples() -> None:
    loop = _loop()
    config = apply_overrides(Config(), {"run.duration": 10.0})  # 5000 samples: far more than the slot allows
    end_by = time.monotonic() + 0.05
    ack = loop._start(m.Start(1, 1, config, "realtime", 0, m.BackendSpec(), end_by=end_by))
    assert ack.ok, ack.message
    steps = 0
    while loop.phase == PhaseCode.RUNNING:
        assert steps < 5000, "the run was not stopped at its end_by"
        loop._step(loop.pacer.wait())
        steps += 1
    # stopped on the first period past end_by: the clock read in that period is at or after it
    assert time.monotonic() >= end_by
    assert loop.phase == PhaseCode.STOPPED and loop.last_voltage == 0.0
    assert steps < 200  # 0.05 s is 25 periods at 2 ms; a loaded machine misses periods, never adds them


def test_a_run_without_end_by_runs_its_duration() -> None:
    loop = _loop()
    config = apply_overrides(Config(), {"run.duration": 0.02})
    assert loop._start(m.Start(1, 1, config, "fast", 0, m.BackendSpec())).ok
    steps = 0
    while loop.phase == PhaseCode.RUNNING:
        loop._step(loop.pacer.wait())
        steps += 1
    assert steps == 10 and loop.phase == PhaseCode.STOPPED  # 0.02 s at 2 ms: every sample of the run

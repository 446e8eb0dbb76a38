"""The loop's run recorder (server.rt.recording): the core's rows, without a per-row Python object."""

from __future__ import annotations

import math
import queue
import tracemalloc

import numpy as np

from flexarm_core import Config, apply_overrides
from flexarm_core.controller import StepSignals
from flexarm_core.record import CHUNK, COLUMNS, Recorder
from server.rt import messages as m
from server.rt.loop import ControlLoop
from server.rt.recording import PeriodRecorder
from server.rt.shared import SharedBlocks


def _signals(k: int) -> StepSignals:
    return StepSignals(t=k * 2e-3, theta_m=math.sin(k), theta_t=math.cos(k), theta_t_ref=k * 1e-3, u=k % 7 - 3.0,
                       omega0_estimate=math.nan if k % 3 else 30.0 + k * 1e-4, residual_ratio=k * 1e-6)


def test_period_recorder_keeps_the_core_recorders_rows() -> None:
    core, ours = Recorder(), PeriodRecorder()
    n = 2 * CHUNK + 17  # two full chunks and an open one
    for k in range(n):
        truth = None if k % 5 == 0 else (k * 1e-2, 31.0)
        core.append(_signals(k), truth)
        ours.append(_signals(k), truth)
        if k in (0, CHUNK - 1, CHUNK, n - 1):
            assert len(ours) == len(core) == k + 1
    assert len(ours.chunks) == len(core.chunks) == 2
    # the same floats stored the same way: equal bit for bit (NaN where the core has NaN)
    np.testing.assert_array_equal(ours.rows(), core.rows())
    np.testing.assert_array_equal(ours.rows(CHUNK + 3), core.rows(CHUNK + 3))
    for name in COLUMNS:
        np.testing.assert_array_equal(ours.columns()[name], core.columns()[name])


def test_period_recorder_keeps_no_python_object_per_row() -> None:
    """The core's open chunk holds a tuple of floats per row (about 240 bytes each), all turned into an array in
    the one period that fills it; ours holds nothing per row beyond its preallocated chunk."""
    recorder = PeriodRecorder()
    recorder.append(_signals(0), None)
    tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        for k in range(1, CHUNK - 1):
            recorder.append(_signals(k), (0.0, 30.0))
        after, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # 64 kB: a few interpreter free-list blocks; the core's Recorder grew by 0.97 MB over these rows
    assert after - before < 64_000, f"the recorder kept {after - before} bytes for {CHUNK - 2} rows"


def test_the_loops_run_records_with_the_period_recorder() -> None:
    loop = ControlLoop(m.LoopSpec(rt_priority=0), SharedBlocks.create(), queue.Queue())
    config = apply_overrides(Config(), {"run.duration": 1.0})
    ack = loop._start(m.Start(1, 1, config, "realtime", 0, m.BackendSpec()))
    assert ack.ok, ack.message
    assert loop.session is not None and isinstance(loop.session.recorder, PeriodRecorder)
    for _ in range(5):
        loop._step(loop.pacer.wait())
    assert loop.session.recorder.rows().shape == (5, len(COLUMNS))

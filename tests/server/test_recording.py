"""The run recorder (flexarm_core.run.record) as the real-time loop uses it: exact rows, a bounded open chunk."""

from __future__ import annotations

import math
import queue
import tracemalloc

import numpy as np

from flexarm_core import Config, apply_overrides
from flexarm_core.run.controller import StepSignals
from flexarm_core.run.record import CHUNK, COLUMNS, Recorder, row
from server.rt import messages as m
from server.rt.loop import ControlLoop
from server.rt.shared import SharedBlocks


def _signals(k: int) -> StepSignals:
    return StepSignals(t=k * 2e-3, theta_m=math.sin(k), theta_t=math.cos(k), theta_t_ref=k * 1e-3, u=k % 7 - 3.0,
                       omega0_estimate=math.nan if k % 3 else 30.0 + k * 1e-4, residual_ratio=k * 1e-6)


def test_the_recorders_rows_are_every_appended_row_across_chunks() -> None:
    recorder, expected = Recorder(), []
    n = 2 * CHUNK + 17  # two full chunks and an open one
    for k in range(n):
        truth = None if k % 5 == 0 else (k * 1e-2, 31.0)
        recorder.append(_signals(k), truth)
        expected.append(row(_signals(k), truth))
        if k in (0, CHUNK - 1, CHUNK, n - 1):
            assert len(recorder) == k + 1
    assert len(recorder.chunks) == 2
    reference = np.array(expected, dtype=float)  # built independently, row by row
    # the same floats stored the same way: equal bit for bit (NaN where the reference has NaN)
    np.testing.assert_array_equal(recorder.rows(), reference)
    np.testing.assert_array_equal(recorder.rows(CHUNK + 3), reference[CHUNK + 3:])
    for i, name in enumerate(COLUMNS):
        np.testing.assert_array_equal(recorder.columns()[name], reference[:, i])


def test_no_period_converts_more_than_a_small_chunk_and_no_row_object_outlives_it() -> None:
    """The period that fills a chunk turns its rows into an array: the chunk must stay small (4096 rows cost the
    real-time loop a missed period every 8 s), and rows older than the open chunk keep no Python object."""
    assert CHUNK <= 512, f"a chunk of {CHUNK} rows is converted in one period"
    recorder = Recorder()
    recorder.append(_signals(0), None)
    n = 16 * CHUNK
    tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        for k in range(1, n):
            recorder.append(_signals(k), (0.0, 30.0))
        after, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    arrays = sum(c.nbytes for c in recorder.chunks)
    # beyond the chunks' arrays: at most the open chunk's tuples (~240 bytes a row) and list slack; 4096-row
    # chunks kept 0.97 MB of tuples here
    assert after - before - arrays < 400 * CHUNK, f"{after - before - arrays} bytes kept beyond the arrays"


def test_the_loops_run_records_every_period() -> None:
    loop = ControlLoop(m.LoopSpec(rt_priority=0), SharedBlocks.create(), queue.Queue())
    config = apply_overrides(Config(), {"run.duration": 1.0})
    ack = loop._start(m.Start(1, 1, config, "realtime", 0, m.BackendSpec()))
    assert ack.ok, ack.message
    assert loop.session is not None
    for _ in range(5):
        loop._step(loop.pacer.wait())
    assert loop.session.recorder.rows().shape == (5, len(COLUMNS))

"""Small pieces checked against independent computations: histogram, frames, store, watchdog."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from flexarm_core import COLUMNS
from server.io.protocol import (
    CommandFrame,
    FrameError,
    MeasurementFrame,
    decode_command,
    decode_measurement,
    encode_command,
    encode_measurement,
    parse_address,
)
from server.records.store import ROW_BYTES, SAMPLES, RunStore, new_run_id
from server.rt.timing import LatenessHistogram
from server.rt.watchdog import HoldLimit, Watchdog


def test_histogram_percentiles_match_numpy_to_the_bin_width() -> None:
    rng = np.random.default_rng(0)
    samples = rng.exponential(20.0, 50_000)  # µs
    hist = LatenessHistogram()
    for x in samples:
        hist.add(float(x))
    fig = hist.figures()
    ordered = np.sort(samples)
    for q, got in ((50, fig.p50_us), (99, fig.p99_us), (99.9, fig.p999_us)):
        # the q-th percentile is the order statistic of rank ceil(q n / 100); the histogram
        # reports the upper edge of its 1 µs bin, so exactly floor(x) + 1
        exact = ordered[int(np.ceil(q / 100 * samples.size)) - 1]
        assert got == np.floor(exact) + 1.0
    assert fig.max_us == samples.max() and fig.periods == samples.size


def test_frames_round_trip_and_match_the_documented_layout() -> None:
    meas = MeasurementFrame(7, 0.25, -1.5e-3, 12.5, 0)
    data = encode_measurement(meas)
    assert len(data) == 36 and data[:4] == b"FX\x01\x01"
    assert struct.unpack("<2sBBIdddI", data)[3:] == (7, 0.25, -1.5e-3, 12.5, 0)
    assert decode_measurement(data) == meas
    cmd = CommandFrame(2**32 - 1, -3.5, 1)
    assert len(encode_command(cmd)) == 20 and decode_command(encode_command(cmd)) == cmd
    with pytest.raises(FrameError):
        decode_measurement(encode_command(cmd))
    with pytest.raises(FrameError):
        decode_command(b"XX" + encode_command(cmd)[2:])
    assert parse_address("127.0.0.1:9000") == ("127.0.0.1", 9000)


def test_store_keeps_whole_rows_only(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    run_id = new_run_id()
    writer = store.create(run_id, metadata={"status": "running"}, params={})
    rows = np.arange(3 * len(COLUMNS), dtype=float).reshape(3, -1)
    writer.append(rows)
    writer.close()
    with open(tmp_path / "runs" / run_id / SAMPLES, "ab") as fh:
        fh.write(b"\x00" * (ROW_BYTES // 2))  # a kill in the middle of a row
    np.testing.assert_array_equal(store.columns(run_id)["t"], rows[:, 0])
    assert store.mark_interrupted() == [run_id]
    assert store.get(run_id)["status"] == "interrupted"


def test_watchdog_trips_after_limit_consecutive_bad_periods() -> None:
    dog = Watchdog(3)
    ts = 2e-3
    assert dog.check(sample_ok=False, hold_s=ts, sample_time_s=ts, backend_reason="x") is None
    assert dog.check(sample_ok=True, hold_s=ts, sample_time_s=ts, backend_reason=None) is None  # one good clears
    assert dog.check(sample_ok=False, hold_s=ts, sample_time_s=ts, backend_reason="x") is None
    assert dog.check(sample_ok=False, hold_s=ts, sample_time_s=ts, backend_reason="x") is None
    reason = dog.check(sample_ok=False, hold_s=ts, sample_time_s=ts, backend_reason="rig gone")
    assert reason is not None and "rig gone" in reason
    dog.reset(HoldLimit(voltage_limit=10.0, arm_s_table=(9e-3,) * 11, rig_s=50e-3))
    assert dog.check(sample_ok=True, hold_s=12e-3, sample_time_s=ts, backend_reason=None) is not None  # one long stall

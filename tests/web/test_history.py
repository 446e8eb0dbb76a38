"""The whole run in bounded memory and min/max-per-pixel decimation (web/history.py), each
held to a plain numpy reference computed from the raw samples."""

from __future__ import annotations

import numpy as np
import pytest

from web.history import MAX_BINS, RAW_SAMPLES, RunHistory, decimate
from web.plots import TelemetryBuffer
from web.source import TELEMETRY_COLUMNS

TS = 0.002  # s, Sec. IV-A sample time
WIDTH = 480  # pixel columns


def rows_of(t: np.ndarray, rng: np.random.Generator, *, k: int = 3, gaps: bool = True) -> np.ndarray:
    """Rows [t, k noisy series]; with ``gaps`` the second series has NaN runs of 1..400 samples."""
    values = np.cumsum(rng.normal(size=(len(t), k)), axis=0)
    if gaps:
        for start in rng.integers(0, len(t), size=12):
            values[start:start + rng.integers(1, 400), 1] = np.nan
    return np.column_stack((t, values))


def raw_decimated(rows: np.ndarray, column_s: float) -> tuple[np.ndarray, np.ndarray]:
    t, v = rows[:, 0], rows[:, 1:]
    return decimate(t, t, v, v, column_s=column_s)


def envelope(part: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least and greatest finite value of each series (column) of ``part``; NaN if none."""
    lo, hi = [], []
    for series in part.T:
        known = series[np.isfinite(series)]
        lo.append(known.min() if len(known) else np.nan)
        hi.append(known.max() if len(known) else np.nan)
    return np.array(lo), np.array(hi)


def reference_envelope(t: np.ndarray, v: np.ndarray, column_s: float) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """Per pixel column (index): the envelope of each series there."""
    columns = np.floor(t / column_s)
    return {c: envelope(v[columns == c]) for c in np.unique(columns)}


def test_a_one_sample_spike_survives_decimation() -> None:
    """10 s at 2 ms into 480 columns (~10 samples each): the spike is a drawn point."""
    rng = np.random.default_rng(1)
    t = TS * np.arange(5000)
    rows = rows_of(t, rng, gaps=False)
    for i in rng.integers(0, 5000, size=20):
        spiked = rows.copy()
        spiked[i, 1] += 1e3
        x, values = raw_decimated(spiked, 10.0 / WIDTH)
        assert len(x) <= 2 * WIDTH + 2  # at most two points per column (+1: 10 s may touch 481 columns)
        assert values[:, 0].max() == spiked[i, 1] and x[np.argmax(values[:, 0])] in t
        down = spiked.copy()
        down[i, 2] -= 1e3
        _, values = raw_decimated(down, 10.0 / WIDTH)
        assert values[:, 1].min() == down[i, 2]


def test_each_column_keeps_the_raw_envelope_and_every_gap() -> None:
    rng = np.random.default_rng(2)
    t = 3.0 + TS * np.arange(7000)  # 14 s, starting off a column edge
    rows = rows_of(t, rng)
    column_s = 10.0 / WIDTH
    x, values = raw_decimated(rows, column_s)
    assert np.all(np.diff(x) > 0)
    assert set(x) <= set(t)  # points sit at sample times
    ref = reference_envelope(t, rows[:, 1:], column_s)
    got_columns = np.floor(x / column_s)
    assert set(got_columns) == set(ref)
    for c, (lo, hi) in ref.items():
        got_lo, got_hi = envelope(values[got_columns == c])
        np.testing.assert_array_equal(got_lo, lo)  # exact: the same floats
        np.testing.assert_array_equal(got_hi, hi)
    # a point holds a value exactly where the raw series has one at that time: no gap filled in
    at = np.searchsorted(t, x)
    np.testing.assert_array_equal(np.isfinite(values), np.isfinite(rows[at, 1:]))
    # and every raw NaN run (even of one sample) has a NaN point inside it
    nan = np.isnan(rows[:, 2])
    edges = np.flatnonzero(np.diff(np.concatenate(([0], nan.astype(int), [0]))))
    for a, b in zip(edges[0::2], edges[1::2], strict=True):
        inside = (x >= t[a]) & (x <= t[b - 1])
        assert np.isnan(values[inside, 1]).any(), (t[a], t[b - 1])


def test_columns_do_not_shimmer_as_the_window_scrolls() -> None:
    rng = np.random.default_rng(3)
    rows = rows_of(TS * np.arange(6000), rng)
    column_s = 4.0 / WIDTH
    a = rows[(rows[:, 0] >= 2.0) & (rows[:, 0] <= 6.0)]
    b = rows[(rows[:, 0] >= 2.37) & (rows[:, 0] <= 6.37)]
    xa, va = raw_decimated(a, column_s)
    xb, vb = raw_decimated(b, column_s)
    lo_edge = (np.floor(2.37 / column_s) + 1) * column_s  # first column both windows hold whole
    hi_edge = np.floor(6.0 / column_s) * column_s
    ka = (xa >= lo_edge) & (xa < hi_edge)
    kb = (xb >= lo_edge) & (xb < hi_edge)
    np.testing.assert_array_equal(xa[ka], xb[kb])
    np.testing.assert_array_equal(va[ka], vb[kb])


def test_the_whole_run_is_kept_in_bins_with_its_envelope() -> None:
    """Small capacities so a short test run overflows them many times."""
    rng = np.random.default_rng(4)
    t = TS * np.arange(200_000)  # 400 s
    rows = rows_of(t, rng, gaps=False)
    rows[123_457, 1] = 1e4  # a spike long since folded into a bin
    h = RunHistory(rows.shape[1], raw_samples=1000, max_bins=64)
    size = h.nbytes
    for i in range(0, len(rows), 667):  # 30 Hz chunks at various sizes
        h.append(rows[i:i + 667])
    assert h.nbytes == size and h.n_bins <= 64
    assert h.t_start == 0.0 and h.t_end == t[-1] and h.total == len(t)
    np.testing.assert_array_equal(h.recent, rows[-len(h.recent):])  # the newest part untouched
    assert len(h.recent) == 1000
    t_first, t_last, lo, hi = h.items(0.0, t[-1])
    assert np.all(t_first[1:] > t_last[:-1]) and np.all(t_last >= t_first)  # disjoint, in order
    # every sample is in exactly one item, and each item's min/max are the raw ones
    starts = np.searchsorted(t, t_first)
    stops = np.searchsorted(t, t_last) + 1
    assert starts[0] == 0 and stops[-1] == len(t) and np.all(starts[1:] == stops[:-1])
    for a, b, mn, mx in zip(starts, stops, lo, hi, strict=True):
        np.testing.assert_array_equal(mn, rows[a:b, 1:].min(axis=0))
        np.testing.assert_array_equal(mx, rows[a:b, 1:].max(axis=0))
    # scrolled back 150 s, the spike is on screen
    x, values = decimate(*h.items(240.0, 250.0), column_s=10.0 / WIDTH)
    bin_s = h.bin_samples * TS  # the items reaching into the window reach out by a bin at most
    assert values[:, 0].max() == 1e4 and 240.0 - bin_s < x[0] and x[-1] < 250.0 + bin_s


def test_a_one_hour_run_at_half_a_millisecond_stays_bounded() -> None:
    """The bound stated in web/history.py: ~27 MB for the dashboard's 13 columns, full resolution
    for the last 32 s, bins of at most 128 samples (64 ms) for the rest of 7.2 M samples."""
    ts = 0.0005
    n = len(TELEMETRY_COLUMNS)
    h = RunHistory(n)
    size = h.nbytes
    # float64: two raw blocks of n columns, and per bin t's min/max plus min and max of the other n - 1
    assert n == 13  # 10 signals, then the residual ratio and the estimator's numerator/denominator
    assert size == (2 * RAW_SAMPLES * n + MAX_BINS * (2 + 2 * (n - 1))) * 8 < 27.5e6
    chunk = 400_000
    for i in range(0, 7_200_000, chunk):
        t = ts * np.arange(i, i + chunk)
        h.append(np.column_stack([t] + [np.sin(t)] * (n - 1)))
    assert h.nbytes == size and h.total == 7_200_000
    assert h.t_start == 0.0 and h.t_end == pytest.approx(3600.0 - ts)
    assert h.bin_samples <= 128 and h.n_bins <= MAX_BINS
    assert len(h.recent) * ts > 32.0


def test_buffer_window_scrolls_back_to_the_start_of_a_long_run() -> None:
    buf = TelemetryBuffer(raw_samples=6000, max_bins=256)  # 12 s at full resolution, 88 s in bins
    t = TS * np.arange(50_000)  # 100 s
    cols = {name: np.cos(t + i) for i, name in enumerate(TELEMETRY_COLUMNS)}
    cols["t"] = t
    cols["omega0_estimate"] = np.where(t < 0.1, np.nan, 15.2)
    for i in range(0, len(t), 1000):
        buf.extend(i + 999, {k: v[i:i + 1000] for k, v in cols.items()})
    assert len(buf) == len(t) and buf.t_start == 0.0
    live = buf.window(10.0)
    assert live["t"][-1] == t[-1] and live["t"][0] >= t[-1] - 10.0
    start = buf.window(10.0, end_s=10.0)
    bin_s = buf.history.bin_samples * TS  # a bin reaching into the window reaches out by a bin at most
    assert start["t"][0] == 0.0 and 10.0 - bin_s < start["t"][-1] < 10.0 + bin_s
    assert np.nanmin(start["omega0_estimate"]) == np.nanmax(start["omega0_estimate"]) == 15.2
    inside = t <= start["t"][-1]
    assert np.max(start["u"]) == np.max(cols["u"][inside]) and np.min(start["u"]) == np.min(cols["u"][inside])

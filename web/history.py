"""The whole run's telemetry in bounded memory, and min/max-per-pixel decimation.

:class:`RunHistory` keeps the newest ``raw_samples`` samples at full resolution and every
older sample folded into at most ``max_bins`` min/max bins (per column the least and the
greatest finite value of the bin, and the times of its first and last sample). Bins start
one sample wide; when there would be more than ``max_bins`` of them, neighbours are merged
in pairs and new bins take twice as many samples (the newest bin is topped up first).
Memory is preallocated and does not grow with the run: :attr:`RunHistory.nbytes` (about
27 MB for the dashboard's 13 telemetry columns, one buffer for all browsers). A 1 h run at
Ts = 0.5 ms (7.2 M samples) keeps its last 32 s at
full resolution and the rest in bins of at most 128 samples (64 ms); at Ts = 2 ms the last 131 s are full resolution.

:func:`decimate` cuts a time range into pixel columns of width ``(t1 - t0) / width_px``
(edges at whole multiples of it, so a scrolling window's columns do not shimmer) and sends,
per column and run of equal finiteness, two points: the least and the greatest value in the
order they occurred, at the times of the run's first and last sample. Nothing visible is
lost: every column's envelope is the raw envelope, and a missing value (NaN) is never folded
into a number: where a column's finiteness changes the column is split, so a gap stays a gap.
In the bins (older than the full-resolution part) a gap shorter than a bin is not kept: a bin
with any value shows its values over its whole span; a bin with none is a gap.
"""

from __future__ import annotations

import math

import numpy as np

from web.source import FloatArray

RAW_SAMPLES = 1 << 16  # full-resolution samples kept: 131 s at Ts = 2 ms, 32.8 s at 0.5 ms
MAX_BINS = 1 << 16  # min/max bins for everything older


class RunHistory:
    """One run's rows (column 0 is the run time ``t`` in s, increasing), oldest first.

    Parameters
    ----------
    n_columns:
        Columns per row, ``t`` first.
    raw_samples:
        How many of the newest rows are kept at full resolution.
    max_bins:
        How many min/max bins hold the older rows (even, >= 2).
    """

    def __init__(self, n_columns: int, *, raw_samples: int = RAW_SAMPLES, max_bins: int = MAX_BINS) -> None:
        if raw_samples < 1 or max_bins < 2 or max_bins % 2:
            raise ValueError(f"raw_samples must be >= 1 (got {raw_samples}) and max_bins even and >= 2 "
                             f"(got {max_bins})")
        self.n_columns, self.raw_samples, self.max_bins = n_columns, raw_samples, max_bins
        # twice the capacity: appends are amortised O(1) (the live part is moved to the front
        # when the end is reached) and the live part is always one contiguous view
        self._raw = np.empty((2 * raw_samples, n_columns))
        self._lo = self._hi = 0
        self._t_first = np.empty(max_bins)
        self._t_last = np.empty(max_bins)
        self._min = np.empty((max_bins, n_columns - 1))
        self._max = np.empty((max_bins, n_columns - 1))
        self.n_bins = 0
        self.bin_samples = 1  # samples per new bin (older bins may hold twice as many)
        self._last_count = 0  # samples in the newest bin (it is topped up to bin_samples)
        self.total = 0  # rows appended since the last clear

    @property
    def nbytes(self) -> int:
        """Bytes held, whatever the run's length (all arrays are preallocated)."""
        return sum(a.nbytes for a in (self._raw, self._t_first, self._t_last, self._min, self._max))

    def clear(self) -> None:
        self._lo = self._hi = 0
        self.n_bins, self.bin_samples, self.total, self._last_count = 0, 1, 0, 0

    @property
    def recent(self) -> FloatArray:
        """The full-resolution rows (a view: ``recent[:, 0]`` is t)."""
        return self._raw[self._lo:self._hi]

    @property
    def t_start(self) -> float:
        """Run time of the oldest row kept (NaN when empty)."""
        if self.n_bins:
            return float(self._t_first[0])
        return float(self._raw[self._lo, 0]) if self._hi > self._lo else math.nan

    @property
    def t_end(self) -> float:
        """Run time of the newest row (NaN when empty)."""
        return float(self._raw[self._hi - 1, 0]) if self._hi > self._lo else math.nan

    def append(self, rows: FloatArray) -> None:
        """Append ``rows`` (shape (n, n_columns), times after the newest row's)."""
        n = len(rows)
        if n == 0:
            return
        if n > self.raw_samples:  # more than the full-resolution part holds: the head goes to bins
            self.append(rows[:n - self.raw_samples])
            rows = rows[n - self.raw_samples:]
            n = len(rows)
        if self._hi + n > len(self._raw):
            live = self._hi - self._lo
            self._raw[:live] = self._raw[self._lo:self._hi]
            self._lo, self._hi = 0, live
        self._raw[self._hi:self._hi + n] = rows
        self._hi += n
        self.total += n
        excess = self._hi - self._lo - self.raw_samples
        if excess > 0:
            self._fold(excess)

    def _fold(self, n: int) -> None:
        """Move the ``n`` oldest full-resolution rows into bins (topping up the last bin first)."""
        rows = self._raw[self._lo:self._lo + n]
        self._lo += n
        k = self.bin_samples
        if self.n_bins and self._last_count < k:
            m = min(k - self._last_count, n)
            self._put(self.n_bins - 1, rows[:m].reshape(1, m, self.n_columns), merge=True)
            self._last_count += m
            rows = rows[m:]
        if len(rows) == 0:
            return
        while self.n_bins + math.ceil(len(rows) / self.bin_samples) > self.max_bins:
            self._merge_pairs()
        k = self.bin_samples
        full = len(rows) - len(rows) % k
        if full:
            self._put(self.n_bins, rows[:full].reshape(full // k, k, self.n_columns), merge=False)
            self.n_bins += full // k
            self._last_count = k
        if full < len(rows):
            rest = len(rows) - full
            self._put(self.n_bins, rows[full:].reshape(1, rest, self.n_columns), merge=False)
            self.n_bins += 1
            self._last_count = rest

    def _put(self, b0: int, groups: FloatArray, *, merge: bool) -> None:
        """Write (or, with ``merge``, fold into) bins ``b0``.. one group of rows each."""
        b1 = b0 + len(groups)
        with np.errstate(invalid="ignore"):  # fmin/fmax skip NaN; an all-NaN bin stays NaN (a gap)
            lo = np.fmin.reduce(groups[:, :, 1:], axis=1)
            hi = np.fmax.reduce(groups[:, :, 1:], axis=1)
        if merge:
            lo, hi = np.fmin(self._min[b0:b1], lo), np.fmax(self._max[b0:b1], hi)
        else:
            self._t_first[b0:b1] = groups[:, 0, 0]
        self._t_last[b0:b1] = groups[:, -1, 0]
        self._min[b0:b1], self._max[b0:b1] = lo, hi

    def _merge_pairs(self) -> None:
        """Halve the bins: each pair becomes one (an odd last bin stays as it is)."""
        m = self.n_bins // 2
        odd = self.n_bins % 2
        self._t_last[:m] = self._t_last[1:2 * m:2]
        self._t_first[:m] = self._t_first[0:2 * m:2]
        self._min[:m] = np.fmin(self._min[0:2 * m:2], self._min[1:2 * m:2])
        self._max[:m] = np.fmax(self._max[0:2 * m:2], self._max[1:2 * m:2])
        if odd:  # the last bin alone: its count stays
            for a in (self._t_first, self._t_last, self._min, self._max):
                a[m] = a[2 * m]
        elif m:  # the last bin merged with a full one
            self._last_count += self.bin_samples
        self.n_bins = m + odd
        self.bin_samples *= 2

    def items(self, t0: float, t1: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Everything between ``t0`` and ``t1`` s, oldest first: (t of the first sample, t of the
        last sample, least values, greatest values) of each bin, then of each full-resolution
        row (one sample: first = last, least = greatest)."""
        b0 = int(np.searchsorted(self._t_last[:self.n_bins], t0, side="left"))
        b1 = int(np.searchsorted(self._t_first[:self.n_bins], t1, side="right"))
        raw = self.recent
        r0 = int(np.searchsorted(raw[:, 0], t0, side="left"))
        r1 = int(np.searchsorted(raw[:, 0], t1, side="right"))
        t_raw, v_raw = raw[r0:r1, 0], raw[r0:r1, 1:]
        if b1 <= b0:
            return t_raw, t_raw, v_raw, v_raw
        return (np.concatenate((self._t_first[b0:b1], t_raw)), np.concatenate((self._t_last[b0:b1], t_raw)),
                np.concatenate((self._min[b0:b1], v_raw)), np.concatenate((self._max[b0:b1], v_raw)))


def decimate(
    t_first: FloatArray, t_last: FloatArray, lo: FloatArray, hi: FloatArray, *, column_s: float
) -> tuple[FloatArray, FloatArray]:
    """Min/max per pixel column of ``column_s`` s (edges at whole multiples of it).

    ``t_first``/``t_last``/``lo``/``hi`` are items as :meth:`RunHistory.items` returns them
    (``lo``, ``hi`` of shape (n, k)). Items are grouped by column and, inside a column, into runs
    where every series keeps its finiteness. Each group gives two points, at its first and last
    item's times, holding per series the group's least and greatest value in the order they
    occurred (one point if the group is one sample). Returns ``(x, values)`` with values of
    shape (len(x), k); a series that is NaN in a group is NaN there (a gap).
    """
    n = len(t_first)
    if n == 0:
        return np.zeros(0), np.zeros((0, lo.shape[1]))
    column = np.floor(t_first / column_s)
    finite = np.isfinite(lo)
    new = np.ones(n, dtype=bool)
    new[1:] = (column[1:] != column[:-1]) | np.any(finite[1:] != finite[:-1], axis=1)
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], n) - 1  # last item of each group
    with np.errstate(invalid="ignore"):
        g_lo = np.fmin.reduceat(lo, starts, axis=0)
        g_hi = np.fmax.reduceat(hi, starts, axis=0)
    counts = np.diff(np.append(starts, n))
    index = np.arange(n)[:, None]
    at_lo = np.minimum.reduceat(np.where(lo == np.repeat(g_lo, counts, axis=0), index, n), starts, axis=0)
    at_hi = np.minimum.reduceat(np.where(hi == np.repeat(g_hi, counts, axis=0), index, n), starts, axis=0)
    lo_first = at_lo <= at_hi
    first = np.where(lo_first, g_lo, g_hi)
    second = np.where(lo_first, g_hi, g_lo)
    x0, x1 = t_first[starts], t_last[ends]
    two = x1 > x0  # a group of one sample is one point
    x = np.empty(len(starts) + int(two.sum()))
    values = np.empty((len(x), lo.shape[1]))
    pos = np.arange(len(starts)) + np.concatenate(([0], np.cumsum(two)[:-1]))  # where each group's first point goes
    x[pos], values[pos] = x0, first
    x[pos[two] + 1], values[pos[two] + 1] = x1[two], second[two]
    return x, values

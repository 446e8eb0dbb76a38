"""Lateness statistics of a paced loop: a 1 µs histogram that never allocates.

Percentiles come from the cumulative histogram, so they are exact to the bin
width (1 µs) over any number of periods; the maximum is kept exactly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

BIN_US = 1.0  # histogram resolution in µs
N_BINS = 20_000  # 0 .. 20 ms; later samples go to the last bin (the maximum stays exact)


@dataclass(frozen=True)
class TimingFigures:
    """Lateness of the loop against its absolute deadlines, all in µs, plus counts.

    ``own_missed``: the missed periods the loop's own work skipped (the CPU time of the period before's
    work ran a whole period past the deadline); the rest of ``missed`` were lost to the machine: while
    the loop waited, or while the CPU was taken from it mid-work. ``work_max_us``: the longest work of a
    period (wake-up to the next wait), wall clock, pauses included.
    """

    periods: int
    missed: int
    p50_us: float
    p99_us: float
    p999_us: float
    max_us: float
    own_missed: int = 0
    work_max_us: float = 0.0

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


class LatenessHistogram:
    """Counts per-period lateness (time past the deadline when the loop woke) in 1 µs bins."""

    def __init__(self) -> None:
        self._counts = np.zeros(N_BINS, dtype=np.int64)
        self.periods = 0
        self.missed = 0
        self.max_us = 0.0
        self.own_missed = 0
        self.work_max_us = 0.0

    def reset(self) -> None:
        self._counts[:] = 0
        self.periods = 0
        self.missed = 0
        self.max_us = 0.0
        self.own_missed = 0
        self.work_max_us = 0.0

    def add(self, lateness_us: float, missed: int = 0, *, own_missed: int = 0, work_us: float = 0.0) -> None:
        """Record one period woken ``lateness_us`` late, which skipped ``missed`` periods, ``own_missed`` of
        them to the work of the period before, which took ``work_us``."""
        index = int(lateness_us / BIN_US)
        self._counts[min(max(index, 0), N_BINS - 1)] += 1
        self.periods += 1
        self.missed += missed
        self.own_missed += own_missed
        if lateness_us > self.max_us:
            self.max_us = lateness_us
        if work_us > self.work_max_us:
            self.work_max_us = work_us

    def percentile_us(self, q: float, cumulative: np.ndarray | None = None) -> float:
        """The ``q``-th percentile (0-100) in µs, the upper edge of the bin holding it."""
        if self.periods == 0:
            return float("nan")
        cum = np.cumsum(self._counts) if cumulative is None else cumulative
        rank = q / 100.0 * self.periods
        index = int(np.searchsorted(cum, rank, side="left"))
        return min((index + 1) * BIN_US, self.max_us) if index < N_BINS - 1 else self.max_us

    def figures(self) -> TimingFigures:
        cum = np.cumsum(self._counts)
        return TimingFigures(
            periods=self.periods,
            missed=self.missed,
            p50_us=self.percentile_us(50.0, cum),
            p99_us=self.percentile_us(99.0, cum),
            p999_us=self.percentile_us(99.9, cum),
            max_us=self.max_us,
            own_missed=self.own_missed,
            work_max_us=self.work_max_us,
        )

"""The loop process's run recorder: each period's row written into a preallocated chunk.

:class:`flexarm_core.record.Recorder` keeps the open chunk as a list of row tuples and turns it
into an array when it is full: 4096 rows (57,344 Python floats) at once, 3.6-5.1 ms of one period
in the loop on the shared 2-core VM, every 8.2 s at 2 ms. That period overran its deadline by
1.5-3 ms (a missed period the bare pacer never has). Here the row goes straight into the chunk's array (about 2 µs a
period), so no period pays for another's rows, and no Python object is kept per row (the loop's
memory does not grow with the run's length in small objects the allocator maps page by page).
"""

from __future__ import annotations

import numpy as np

from flexarm_core.controller import StepSignals
from flexarm_core.record import CHUNK, COLUMNS, Recorder, row


class PeriodRecorder(Recorder):
    """A :class:`~flexarm_core.record.Recorder` whose open chunk is an array, filled one row per period.

    Same rows, columns and chunks as the core's (the tests compare them); ``rows()`` returns
    shape (n, len(COLUMNS)).
    """

    def __init__(self) -> None:
        super().__init__()
        self._chunk = np.empty((CHUNK, len(COLUMNS)))
        self._filled = 0

    def __len__(self) -> int:
        return len(self.chunks) * CHUNK + self._filled

    def append(self, s: StepSignals, truth: tuple[float, float] | None) -> None:
        self._chunk[self._filled] = row(s, truth)
        self._filled += 1
        if self._filled == CHUNK:
            self.chunks.append(self._chunk)
            # the next chunk (0.46 MB) now: with the loop's memory locked it is faulted in at once, ~0.1 ms
            self._chunk = np.empty((CHUNK, len(COLUMNS)))
            self._filled = 0

    def rows(self, start: int = 0) -> np.ndarray:
        return np.concatenate([*self.chunks, self._chunk[: self._filled]])[start:]

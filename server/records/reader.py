"""Whole rows of a record's ``samples.f64`` in bounded memory.

The sample file only grows, in whole rows of little-endian float64 (``server.records.store``);
a reader racing a writer, or a record cut by a kill, may see a partial last row, which is
ignored. Every export reads the samples through :func:`iter_rows`, so none holds more than
``chunk_rows`` rows of the file at once.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np


def iter_rows(samples_path: Path, *, columns: int, chunk_rows: int = 65536) -> Iterator[np.ndarray]:
    """Yield the file's whole rows as float64 arrays of shape ``(n, columns)``, ``1 <= n <= chunk_rows``.

    Parameters
    ----------
    samples_path : Path
        A ``samples.f64`` file (rows of ``columns`` little-endian float64).
    columns : int
        Values per row (``len(flexarm_core.record.COLUMNS)`` for a run record).
    chunk_rows : int
        Most rows per yielded array; memory is about ``8 * columns * chunk_rows`` bytes.

    Notes
    -----
    The size is taken once when the file is opened: rows appended later (a live run)
    are not read, and a trailing partial row is ignored. Each array is a fresh copy.
    """
    if columns < 1 or chunk_rows < 1:
        raise ValueError(f"columns and chunk_rows must be >= 1, got {columns} and {chunk_rows}")
    row_bytes = 8 * columns
    with open(samples_path, "rb") as fh:
        left = (fh.seek(0, 2) // row_bytes)  # whole rows present now
        fh.seek(0)
        while left > 0:
            n = min(chunk_rows, left)
            buf = fh.read(n * row_bytes)
            n = len(buf) // row_bytes  # shorter only if the file shrank under us
            if n == 0:
                return
            yield np.frombuffer(buf[: n * row_bytes], dtype="<f8").reshape(n, columns).astype(np.float64)
            left -= n

"""Reading a run's ``samples.f64`` in fixed-size blocks of whole rows (constant memory).

The CSV download and the record exports read the sample file through
:func:`iter_rows`, so no reader ever holds more than ``chunk_rows`` rows,
however long the run.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

#: 8 bytes per value: the store writes little-endian float64 (:mod:`server.records.store`)
VALUE_BYTES = 8


def iter_rows(samples_path: Path, *, columns: int, chunk_rows: int = 65536) -> Iterator[np.ndarray]:
    """Yield the rows of ``samples_path`` as float64 arrays of shape (<= chunk_rows, columns).

    Only the whole rows present when the file is opened are read (a live run's file keeps
    growing; its trailing partial row is ignored), so one pass gives a consistent prefix.
    Each yielded array is freshly allocated: a consumer may keep it.

    Parameters
    ----------
    samples_path : the ``samples.f64`` file (rows of little-endian float64).
    columns : values per row (``len(record.COLUMNS)``).
    chunk_rows : most rows per yielded array (memory per step: ``8 * columns * chunk_rows`` bytes).
    """
    if columns < 1 or chunk_rows < 1:
        raise ValueError(f"columns and chunk_rows must be >= 1, got {columns} and {chunk_rows}")
    row_bytes = VALUE_BYTES * columns
    with open(samples_path, "rb") as fh:
        rows_left = os.fstat(fh.fileno()).st_size // row_bytes
        while rows_left > 0:
            n = min(chunk_rows, rows_left)
            block = np.empty((n, columns), dtype="<f8")
            got = fh.readinto(block.data.cast("B"))
            whole = (got or 0) // row_bytes
            if whole < n:  # the file shrank under us (replaced or truncated): stop at what is whole
                if whole:
                    yield block[:whole]
                return
            yield block
            rows_left -= n


"""Reading a run's ``samples.f64`` in fixed-size blocks of whole rows (constant memory).

The CSV download and the record exports read the sample file through
:func:`iter_rows`, so no reader ever holds more than ``chunk_rows`` rows,
however long the run.

A record keeps the row layout it was written with (``metadata.json`` ``"columns"``): one
written before columns were added to :data:`flexarm_core.run.record.COLUMNS` (they are only ever
appended) is read with the newer columns NaN (:func:`record_width`), never misaligned.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from flexarm_core.run.record import COLUMNS

#: 8 bytes per value: the store writes little-endian float64 (:mod:`server.records.store`)
VALUE_BYTES = 8


def record_width(samples_path: Path) -> int | None:
    """Values per row ``samples_path`` was written with, from its ``metadata.json``; None if that
    does not say (then the reader's own width applies). Raises ValueError for a layout that is
    not a prefix of :data:`~flexarm_core.run.record.COLUMNS` (no column can be put in its place)."""
    try:
        meta = json.loads((samples_path.parent / "metadata.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return layout_width(meta, where=samples_path.parent.name)


def layout_width(meta: object, *, where: str) -> int | None:
    """:func:`record_width` from metadata already read (``meta``, the record's ``metadata.json``)."""
    names = meta.get("columns") if isinstance(meta, dict) else None
    if not isinstance(names, list) or not names:
        return None
    if tuple(names) != COLUMNS[: len(names)]:
        raise ValueError(f"{where}: the record's columns {names} are not a prefix of {list(COLUMNS)}")
    return len(names)


def iter_rows(samples_path: Path, *, columns: int, chunk_rows: int = 65536) -> Iterator[np.ndarray]:
    """Yield the rows of ``samples_path`` as float64 arrays of shape (<= chunk_rows, columns).

    Only the whole rows present when the file is opened are read (a live run's file keeps
    growing; its trailing partial row is ignored), so one pass gives a consistent prefix.
    Each yielded array is freshly allocated: a consumer may keep it.

    Parameters
    ----------
    samples_path : the ``samples.f64`` file (rows of little-endian float64).
    columns : values per row (``len(record.COLUMNS)``); a record written with fewer
        (:func:`record_width`) has the missing ones NaN.
    chunk_rows : most rows per yielded array (memory per step: ``8 * columns * chunk_rows`` bytes).
    """
    if columns < 1 or chunk_rows < 1:
        raise ValueError(f"columns and chunk_rows must be >= 1, got {columns} and {chunk_rows}")
    width = record_width(samples_path) or columns
    if width > columns:
        raise ValueError(f"{samples_path}: rows of {width} values, more than the {columns} asked for")
    if width < columns:
        for block in _iter_rows(samples_path, width, chunk_rows):
            out = np.full((block.shape[0], columns), np.nan)
            out[:, :width] = block
            yield out
        return
    yield from _iter_rows(samples_path, columns, chunk_rows)


def _iter_rows(samples_path: Path, columns: int, chunk_rows: int) -> Iterator[np.ndarray]:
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


"""A run's samples as CSV text, produced block by block in constant memory.

Values are written with ``%.17g``: 17 significant digits identify every float64
exactly, so parsing the text gives back the stored bits (``repr`` would too, but
costs about three times as much per value). The text is made by one C-level
``%`` per block of :data:`FORMAT_ROWS` rows, so a thread formatting a download
holds the GIL a few milliseconds at a time and the event loop keeps answering.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from server.records.reader import iter_rows

#: rows per ``%`` call: ~6k values, a few ms of GIL on a loaded laptop core
FORMAT_ROWS = 512
#: rows read per step of a download: ~0.7 MB of float64 and ~2 MB of text at 11 columns
CHUNK_ROWS = 8192
#: one download formats at a time: formatting holds the GIL, so more would add no throughput,
#: only more threads for the event loop to wait behind (``/api/state`` would slow with each)
_FORMATTING = threading.Lock()


@functools.lru_cache(maxsize=8)
def _row_format(columns: int, rows: int) -> str:
    return ("%.17g," * (columns - 1) + "%.17g\n") * rows


def format_rows(block: np.ndarray) -> bytes:
    """Rows of shape (n, columns) as CSV lines (ASCII), values round-tripping exactly."""
    n, columns = block.shape
    parts = []
    for start in range(0, n, FORMAT_ROWS):
        part = block[start:start + FORMAT_ROWS]
        parts.append(_row_format(columns, part.shape[0]) % tuple(part.ravel().tolist()))
    return "".join(parts).encode("ascii")


def iter_csv(samples_path: Path, *, columns: Sequence[str], chunk_rows: int = CHUNK_ROWS) -> Iterator[bytes]:
    """The header line, then the rows of ``samples_path`` in pieces of at most ``chunk_rows`` rows."""
    yield (",".join(columns) + "\n").encode("ascii")
    for block in iter_rows(samples_path, columns=len(columns), chunk_rows=chunk_rows):
        with _FORMATTING:
            text = format_rows(block)
        yield text

"""A run's samples as CSV (the format of ``flexarm simulate --csv``), streamed from the record."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from flexarm_core.run.record import COLUMNS
from server.records.csvtext import format_rows
from server.records.export_source import RecordSource, from_run_dir
from server.textfiles import open_atomic

CSV_CHUNK_ROWS = 4096  # rows per read: each becomes Python floats and text (~1 MB) while written


def csv_lines(src: RecordSource) -> Iterator[str]:
    """The header, then one block of lines per chunk of rows, in the download's format
    (:func:`server.records.csvtext.format_rows`: ``%.17g``, which round-trips every float64)."""
    yield ",".join(COLUMNS) + "\n"
    for chunk in src.rows(CSV_CHUNK_ROWS):
        yield format_rows(chunk).decode("ascii")


def write_csv(src: RecordSource, out_path: Path) -> None:
    """Write ``src``'s samples as CSV at ``out_path`` (atomically)."""
    with open_atomic(out_path, "w", encoding="utf-8", newline="") as fh:
        for block in csv_lines(src):
            fh.write(block)


def export_csv(run_dir: Path, out_path: Path) -> None:
    """The samples of the record in ``run_dir`` as CSV at ``out_path``."""
    write_csv(from_run_dir(run_dir), out_path)

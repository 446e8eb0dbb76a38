"""Marked sections of bench/RESULTS.md that a benchmark owns: ``<!-- name:begin -->`` ... ``<!-- name:end -->``.

bench/report.py rewrites the file whole but keeps these blocks; each bench replaces only its own.
"""

from __future__ import annotations

from pathlib import Path


def write_section(path: Path, section: str, *, begin: str, end: str, after: str | None = None,
                  title: str | None = None) -> None:
    """Replace the text between ``begin`` and ``end`` in ``path``; other text stays.

    If the markers are absent the block goes right after the marker ``after`` when that is in
    the file, else at the end, under the heading ``title`` if given.
    """
    text = path.read_text() if path.exists() else ""
    block = f"{begin}\n{section}\n{end}"
    if begin in text and end in text:
        head, _, rest = text.partition(begin)
        _, _, tail = rest.partition(end)
        text = head + block + tail
    elif after is not None and after in text:
        head, _, tail = text.partition(after)
        text = head + after + "\n\n" + block + tail
    else:
        heading = f"\n\n{title}" if title else ""
        text = text.rstrip("\n") + heading + "\n\n" + block + "\n"
    path.write_text(text)

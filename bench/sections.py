"""Marked sections of bench/RESULTS.md that a benchmark owns: ``<!-- name:begin -->`` ... ``<!-- name:end -->``.

Each bench replaces only its own block (bench/report.py's too); the rest of the file stays as it is.
Files are replaced whole (a temporary file renamed over), so a bench stopped mid-write loses nothing.
"""

from __future__ import annotations

import os
from pathlib import Path


def replace_section(text: str, section: str, *, begin: str, end: str, after: str | None = None,
                    title: str | None = None) -> str:
    """``text`` with the block between ``begin`` and ``end`` replaced by ``section``; other text stays.

    If the markers are absent the block goes right after the marker ``after`` when that is in
    the text, else at the end, under the heading ``title`` if given.
    """
    block = f"{begin}\n{section}\n{end}"
    if begin in text and end in text:
        head, _, rest = text.partition(begin)
        _, _, tail = rest.partition(end)
        return head + block + tail
    if after is not None and after in text:
        head, _, tail = text.partition(after)
        return head + after + "\n\n" + block + tail
    heading = f"\n\n{title}" if title else ""
    return text.rstrip("\n") + heading + "\n\n" + block + "\n"


def write_text_whole(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed over it (all or nothing)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_section(path: Path, section: str, *, begin: str, end: str, after: str | None = None,
                  title: str | None = None) -> None:
    """:func:`replace_section` on the file at ``path``, written whole."""
    text = path.read_text() if path.exists() else ""
    write_text_whole(path, replace_section(text, section, begin=begin, end=end, after=after, title=title))

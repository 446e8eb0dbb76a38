"""Files written whole or not at all: temp file in the same directory, fsync, rename.

The one implementation; :mod:`server.records.atomic` (the run records' JSON) builds on it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()


def fsync_dir(path: Path) -> None:
    """Make a rename or create in ``path`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def open_atomic(path: Path, mode: str = "wb", **kw: Any) -> Iterator[IO[Any]]:
    """A file to stream into that replaces ``path`` only when the block ends cleanly.

    The temp file is hidden (``.name.*.tmp``) beside ``path``: readers that skip dot files never
    see it; it is fsynced and renamed onto ``path`` on a clean exit, removed on an error, so a
    crash leaves the old file or the new one, never a mix. ``mode`` and ``kw`` as for ``open``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; a plain open() would honour the umask
        with os.fdopen(fd, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data``; a crash leaves the old file or the new one, never a mix."""
    with open_atomic(path, "wb") as f:
        f.write(data)


def write_text_atomic(path: Path, text: str) -> None:
    write_bytes_atomic(path, text.encode())

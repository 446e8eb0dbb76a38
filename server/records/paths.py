"""Run ids and paths under the data directory that cannot point outside it.

The API checks every id and file it serves here before the store opens anything:
a strict id pattern (no dots, slashes, NUL or other tricks), then the *resolved*
path (symlinks followed) must still lie inside the resolved runs directory.
"""

from __future__ import annotations

import re
from pathlib import Path

#: ``20240131T120000-1a2b3c`` (what :func:`server.records.store.new_run_id` makes), nothing else.
RUN_ID_PATTERN = r"^[0-9]{8}T[0-9]{6}-[0-9a-f]{6}$"
_RUN_ID = re.compile(RUN_ID_PATTERN)


class PathEscapeError(ValueError):
    """A run id or file name that is malformed or resolves outside the runs directory."""


def check_run_id(run_id: str) -> str:
    """``run_id`` if it matches :data:`RUN_ID_PATTERN` exactly (``fullmatch``: no trailing newline)."""
    if not _RUN_ID.fullmatch(run_id):
        raise PathEscapeError(f"not a run id: {run_id!r}")
    return run_id


def contained(root: Path, *parts: str) -> Path:
    """``root / parts...`` resolved, if it stays inside the resolved ``root``; else PathEscapeError.

    Symlinks anywhere on the way (the run's directory, a file in it) are followed first,
    so a link pointing out of ``root`` is refused; a path that does not exist yet is
    resolved as far as it exists (``strict=False``).
    """
    for part in parts:
        if "\x00" in part or Path(part).is_absolute():
            raise PathEscapeError(f"not a relative path component: {part!r}")
    base = root.resolve()
    target = base.joinpath(*parts).resolve()
    if not target.is_relative_to(base) or target == base:
        raise PathEscapeError(f"{'/'.join(parts)!r} is outside {base}")
    return target


def run_path(runs_dir: Path, run_id: str, *files: str) -> Path:
    """The resolved directory of ``run_id`` after checking the id, that the directory resolves
    inside ``runs_dir`` and that each of ``files`` resolves inside that directory."""
    directory = contained(runs_dir, check_run_id(run_id))
    for name in files:
        contained(directory, name)
    return directory

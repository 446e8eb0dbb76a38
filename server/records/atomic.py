"""Writes that are either wholly there or not at all, and JSON that is always valid."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from server.jsonsafe import json_safe
from server.textfiles import fsync_dir, write_text_atomic

__all__ = ["fsync_dir", "json_safe", "read_json", "write_json_atomic"]


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (:func:`server.textfiles.write_text_atomic`).

    A reader sees the old file or the new one, never a part; a crash leaves at most
    a hidden ``.tmp`` file, which readers ignore.
    """
    write_text_atomic(path, json.dumps(json_safe(obj), indent=2, allow_nan=False))


def read_json(path: Path) -> Any:
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)

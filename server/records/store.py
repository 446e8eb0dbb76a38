"""The run store: one directory per run under ``<data_dir>/runs``.

Layout of ``runs/<run_id>/``:

- ``metadata.json``: id, kind, status (running, finished, stopped, fault,
  interrupted), scenario, mode, backend, seed, times, fault reason, timing figures;
- ``params.json``: the nested parameters the run started with;
- ``param_log.json``: parameter changes with their run time;
- ``summary.json``: the ``flexarm simulate --json`` summary plus timing, at the end;
- ``known_omega0.json``: a simulated run's tip-error ratio to a loop that knew omega0,
  written once by a replay after the run (server/lab/known_ratio.py; simulation only);
- ``samples.f64``: the sampled data, rows of ``record.COLUMNS`` as little-endian
  float64, appended in whole rows and flushed at least every 0.5 s.

JSON files are replaced atomically; the sample file only ever grows, and a
reader keeps whole rows only, so a kill at any instant leaves a valid record.
"""

from __future__ import annotations

import datetime as dt
import os
import re
import secrets
import shutil
import threading
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_core.run.record import COLUMNS, to_csv
from server.records.atomic import fsync_dir, read_json, write_json_atomic
from server.records.reader import VALUE_BYTES, iter_rows, layout_width

SAMPLES = "samples.f64"
ROW_BYTES = 8 * len(COLUMNS)
_RUN_ID = re.compile(r"^[0-9]{8}T[0-9]{6}-[0-9a-f]{6}$")
LIVE_STATUSES = {"running"}


class UnknownRunError(KeyError):
    """No run with that id in the store."""


class _IdClock:
    """Run ids in start order: the UTC time to the microsecond, never the same twice in this process."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last = dt.datetime.min.replace(tzinfo=dt.UTC)

    def next(self) -> dt.datetime:
        with self._lock:
            self._last = max(dt.datetime.now(dt.UTC), self._last + dt.timedelta(microseconds=1))
            return self._last


_ID_CLOCK = _IdClock()


def new_run_id() -> str:
    """``20240131T120000-0f4a3c``: the UTC start time to the second, then its microsecond in five hex
    digits and one random digit, so name order is start order within a second too (a random suffix
    used to sort two runs started in one second at random, and "newest" could be the older)."""
    now = _ID_CLOCK.next()
    return f"{now:%Y%m%dT%H%M%S}-{now.microsecond:05x}{secrets.randbelow(16):x}"


def utc_now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")


class RunWriter:
    """Appends samples to one run and rewrites its JSON files atomically."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.rows_written = 0
        self._fd = os.open(directory / SAMPLES, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def append(self, rows: np.ndarray) -> None:
        """Append rows of shape (n, len(COLUMNS)) in one write, so a kill cuts between rows."""
        if rows.size == 0:
            return
        data = np.ascontiguousarray(rows, dtype="<f8").tobytes()
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self.rows_written += rows.shape[0]

    def sync(self) -> None:
        os.fsync(self._fd)

    def write_json(self, name: str, obj: Any) -> None:
        write_json_atomic(self.directory / name, obj)

    def update_metadata(self, **changes: Any) -> dict[str, Any]:
        meta = read_json(self.directory / "metadata.json")
        meta.update(changes)
        self.write_json("metadata.json", meta)
        return meta

    def close(self) -> None:
        if self._fd >= 0:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = -1


class RunStore:
    """All run records under ``data_dir``."""

    def __init__(self, data_dir: Path | str) -> None:
        self.data_dir = Path(data_dir)
        self.runs_dir = self.data_dir / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)

    def _dir(self, run_id: str) -> Path:
        if not _RUN_ID.match(run_id) or not (self.runs_dir / run_id / "metadata.json").is_file():
            raise UnknownRunError(run_id)
        return self.runs_dir / run_id

    def staging_dir(self, run_id: str) -> Path:
        """Where ``run_id`` is built before it is published (hidden: :meth:`page` skips it)."""
        return self.runs_dir / f".{run_id}.new"

    def create(self, run_id: str, *, metadata: dict[str, Any], params: dict[str, Any],
               publish: bool = True) -> RunWriter:
        """Make the run's directory; it becomes visible (renamed into place) with all files valid.

        With ``publish=False`` the writer writes into the hidden staging directory and the run
        appears only on :meth:`publish` (a record that must never be seen half-written: a
        headless experiment, which a cancelled job may leave behind)."""
        staging = self.staging_dir(run_id)
        staging.mkdir()
        write_json_atomic(staging / "params.json", params)
        write_json_atomic(staging / "param_log.json", [])
        write_json_atomic(staging / "metadata.json", {"id": run_id, "created": utc_now(), **metadata})
        (staging / SAMPLES).touch()
        if not publish:
            return RunWriter(staging)
        return RunWriter(self.publish(run_id))

    def publish(self, run_id: str) -> Path:
        """Rename the staged ``run_id`` into place (atomic); returns its directory."""
        final = self.runs_dir / run_id
        os.replace(self.staging_dir(run_id), final)
        fsync_dir(self.runs_dir)
        return final

    def discard_staged(self, run_id: str) -> None:
        """Remove a staged, never published ``run_id`` (nothing if there is none)."""
        shutil.rmtree(self.staging_dir(run_id), ignore_errors=True)

    def delete(self, run_id: str) -> None:
        shutil.rmtree(self._dir(run_id))

    def mark_interrupted(self, live: set[str] | None = None) -> list[str]:
        """Runs left ``running`` by a server that died become ``interrupted``; returns their ids."""
        marked = []
        for meta in self.list():
            if meta.get("status") in LIVE_STATUSES and meta["id"] not in (live or set()):
                directory = self.runs_dir / meta["id"]
                rows = _rows(directory / SAMPLES, meta)
                write_json_atomic(directory / "metadata.json", {
                    **meta, "status": "interrupted", "samples": rows,
                    "fault_reason": "the server stopped before the run ended; samples kept up to then",
                })
                marked.append(meta["id"])
        return marked

    def ids(self) -> list[str]:
        """Ids of every run directory, newest first, from the names alone (no file is opened).

        Ids start with the UTC start time, so name order is time order; a name that is a
        symlink is left out (it may point anywhere)."""
        with os.scandir(self.runs_dir) as entries:
            names = [e.name for e in entries
                     if _RUN_ID.match(e.name) and not e.is_symlink() and e.is_dir(follow_symlinks=False)]
        return sorted(names, reverse=True)

    def metadata(self, run_id: str) -> dict[str, Any] | None:
        """The run's metadata with its current sample count, or None if it cannot be read."""
        directory = self.runs_dir / run_id
        try:
            meta: dict[str, Any] = read_json(directory / "metadata.json")
            meta["samples"] = _rows(directory / SAMPLES, meta)
        except (OSError, ValueError):
            return None
        return meta

    def list(self) -> list[dict[str, Any]]:
        """Metadata of every run, oldest first (reads every record: for start-up, not per request)."""
        return [m for m in map(self.metadata, reversed(self.ids())) if m is not None]

    def get(self, run_id: str) -> dict[str, Any]:
        """Metadata, summary (None while running), parameters, the parameter-change log and the
        known-omega0 figures (None until the replay wrote them, and always on hardware)."""
        directory = self._dir(run_id)
        meta = read_json(directory / "metadata.json")
        meta["samples"] = _rows(directory / SAMPLES, meta)
        summary_path, known_path = directory / "summary.json", directory / "known_omega0.json"
        return {
            **meta,
            "summary": read_json(summary_path) if summary_path.is_file() else None,
            "known_omega0": read_json(known_path) if known_path.is_file() else None,
            "params": read_json(directory / "params.json"),
            "param_log": read_json(directory / "param_log.json"),
        }

    def columns(self, run_id: str) -> dict[str, np.ndarray]:
        """The sampled data as ``record.COLUMNS`` arrays (whole rows only)."""
        blocks = list(iter_rows(self._dir(run_id) / SAMPLES, columns=len(COLUMNS)))
        data = np.concatenate(blocks) if blocks else np.empty((0, len(COLUMNS)))
        return {name: data[:, i].copy() for i, name in enumerate(COLUMNS)}

    def samples_path(self, run_id: str) -> Path:
        """The run's ``samples.f64`` (read it with :func:`server.records.reader.iter_rows`)."""
        return self._dir(run_id) / SAMPLES

    def csv(self, run_id: str) -> str:
        """The data as the CLI writes it (:func:`flexarm_core.run.record.to_csv`); the API streams instead."""
        return to_csv(self.columns(run_id))


def _rows(samples: Path, meta: dict[str, Any]) -> int:
    """Whole rows in ``samples``, in the layout its record's metadata ``meta`` (already read) says
    it was written with (server.records.reader)."""
    return samples.stat().st_size // (VALUE_BYTES * (layout_width(meta, where=samples.parent.name) or len(COLUMNS)))

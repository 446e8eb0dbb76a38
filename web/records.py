"""Recorded runs as the dashboard sees them: a small interface, :class:`RecordLibrary`.

The dashboard never opens a record itself (web/ never imports server/): the server gives it a
library over its run store (``server/records/library.py``), tests give it the same one or
:class:`web.fake_records.FakeRecordLibrary`. Both calls are bounded: :meth:`RecordLibrary.page`
reads one page of records (newest first), :meth:`RecordLibrary.load` returns a run's samples
decimated to at most ``max_rows`` rows (read in chunks, never the whole file at once).

They do file I/O, so the dashboard calls them on a loader thread of its own (never on the
frame thread, never in a GUI callback, never on the control loop's path).

Units as in :mod:`web.source`: s, rad, rad/s, V.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypedDict, runtime_checkable

import numpy as np

from web.source import TELEMETRY_COLUMNS, FloatArray, Identification, RunLabels

#: Most rows a replay holds per record: 120 s at 5 ms (the recorder samples at 2 ms; a replay
#: frame at 30 Hz and 10x covers 0.33 s, so 5 ms steps still give 66 samples per frame).
MAX_REPLAY_ROWS = 24_000
PAGE_SIZE = 8
MAX_PAGE_SIZE = 100


class RecordSummary(TypedDict):
    """One line of the list of records.

    ``created`` is the ISO UTC start time; ``omega0_final`` rad/s is the value the controller
    used at the end (None if unknown); ``status`` the record's (finished, stopped, fault,
    interrupted, running); ``outcome`` a short text of how it ended; ``duration_s`` s."""

    run_id: str
    created: str
    kind: str
    scenario: str | None
    mode: str
    method: str | None
    adapt: bool | None
    duration_s: float | None
    omega0_final: float | None
    status: str
    outcome: str
    samples: int
    tip_mass_kg: float | None
    payload_change: str | None
    delta_s: float | None
    identified: str


def run_facts(params: Mapping[str, Any], *, identifications: Sequence[Mapping[str, Any]],
              payload_events: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """What tells one record from another in the list: its tip mass (kg), its payload change
    ("0.055 kg at 5.00 s", the events' if any, else the scheduled one), its estimator's Δ (s)
    and its last identification's result ("15.20 rad/s accepted" / "... not accepted" / "none")."""

    def number(group: str, name: str) -> float | None:
        value = (params.get(group) or {}).get(name)
        return float(value) if isinstance(value, int | float) and math.isfinite(value) else None

    changes = [f"{float(e['tip_mass']):.3f} kg at {float(e['t']):.2f} s" for e in payload_events
               if isinstance(e.get("tip_mass"), int | float) and isinstance(e.get("t"), int | float)]
    scheduled, new_mass = number("payload", "change_time"), number("payload", "new_tip_mass")
    if not changes and scheduled is not None and new_mass is not None:
        changes = [f"{new_mass:.3f} kg at {scheduled:.2f} s"]
    done = [i for i in identifications if isinstance(i.get("omega0_estimate"), int | float)]
    if done:
        last = done[-1]
        accepted = last.get("accepted")
        verdict = "accepted" if accepted is True else "not accepted" if accepted is False else ""
        identified = f"{float(last['omega0_estimate']):.2f} rad/s {verdict}".rstrip()
    else:
        identified = "none"
    return {"tip_mass_kg": number("plant", "tip_mass"), "payload_change": ", ".join(changes) or None,
            "delta_s": number("estimator", "delta"), "identified": identified}


class RecordPage(TypedDict):
    """``records`` from ``offset`` on (newest first) of ``total`` records."""

    records: list[RecordSummary]
    offset: int
    total: int


@dataclass
class RecordedRun:
    """A record loaded for replay or overlay.

    ``columns`` maps every :data:`~web.source.TELEMETRY_COLUMNS` name to a float64 array
    (oldest first, every ``stride``-th recorded row plus the last one); ``labels`` are the
    record's own (its metadata and parameters, never a control's value);
    ``identifications`` its identification windows (from its summary; empty if none)."""

    summary: RecordSummary
    labels: RunLabels
    columns: dict[str, FloatArray]
    identifications: list[Identification] = field(default_factory=list)
    params: dict[str, dict[str, object]] = field(default_factory=dict)
    backend: str = "simulated"
    stride: int = 1

    @property
    def duration_s(self) -> float:
        """Run time of the last sample (s); 0 for an empty record."""
        t = self.columns["t"]
        return float(t[-1]) if len(t) else 0.0


class RecordError(LookupError):
    """A record that does not exist or cannot be read (the message names it)."""


@runtime_checkable
class RecordLibrary(Protocol):
    """Where the dashboard finds recorded runs."""

    def page(self, *, offset: int = 0, limit: int = PAGE_SIZE) -> RecordPage:
        """Records ``offset`` .. ``offset + limit - 1``, newest first (ValueError for a bad range)."""
        ...

    def load(self, run_id: str, *, max_rows: int = MAX_REPLAY_ROWS) -> RecordedRun:
        """The record ``run_id`` decimated to at most ``max_rows`` rows (RecordError if unknown)."""
        ...


def check_page(offset: int, limit: int) -> None:
    """ValueError naming the allowed range unless ``0 <= offset`` and ``1 <= limit <= MAX_PAGE_SIZE``."""
    if not isinstance(offset, int) or offset < 0:
        raise ValueError(f"offset must be an integer >= 0, got {offset!r}")
    if not isinstance(limit, int) or not 1 <= limit <= MAX_PAGE_SIZE:
        raise ValueError(f"limit must be an integer in [1, {MAX_PAGE_SIZE}], got {limit!r}")


def check_max_rows(max_rows: int) -> None:
    if not isinstance(max_rows, int) or max_rows < 2:
        raise ValueError(f"max_rows must be an integer >= 2, got {max_rows!r}")


def stride_for(n_rows: int, max_rows: int) -> int:
    """The decimation stride that keeps at most ``max_rows`` rows of ``n_rows`` (the last row is
    always kept, so one row less goes to the stride)."""
    return max(1, math.ceil(n_rows / max(1, max_rows - 1)))


class Decimator:
    """Keeps every ``stride``-th row (absolute index 0, s, 2s, ...) of chunks fed in order, and the
    last row: the memory is the kept rows, whatever the record's length."""

    def __init__(self, stride: int) -> None:
        self.stride = stride
        self._seen = 0
        self._kept: list[np.ndarray] = []
        self._last: np.ndarray | None = None

    def feed(self, chunk: np.ndarray) -> None:
        n = chunk.shape[0]
        if n == 0:
            return
        first = (-self._seen) % self.stride
        self._kept.append(chunk[first::self.stride].copy())
        self._last = chunk[-1].copy()
        self._seen += n

    def rows(self, width: int) -> np.ndarray:
        """The kept rows, shape (k, ``width``)."""
        if self._last is None:
            return np.zeros((0, width))
        rows = np.concatenate(self._kept)
        if (self._seen - 1) % self.stride != 0:  # the last row was not on the stride
            rows = np.vstack((rows, self._last))
        return rows


def empty_columns() -> dict[str, FloatArray]:
    return {name: np.zeros(0) for name in TELEMETRY_COLUMNS}


def final_omega0(omega0_used: FloatArray) -> float | None:
    """The last finite value of the controller's omega0 (rad/s), or None."""
    finite = omega0_used[np.isfinite(omega0_used)]
    return float(finite[-1]) if len(finite) else None


def record_name(summary: RecordSummary) -> str:
    """A short name for a legend or a dropdown: start time (UTC), scenario, method, adapt."""
    when = summary["run_id"][9:15]
    when = f"{when[0:2]}:{when[2:4]}:{when[4:6]}" if when.isdigit() else summary["run_id"]
    adapt = "fixed ω0" if summary["adapt"] is False else "adaptive"
    return f"{when} {summary['scenario'] or 'params'} {summary['method'] or '?'} {adapt}"

"""What the live Foxglove bridge publishes: the lab's newest sample and what changed since the last look.

:class:`LabSampler` reads what ``GET /api/state`` and the dashboard read (the loop's shared
memory through :meth:`Engine.latest`, the identification windows the pump keeps in
``Lab.identifications``, the recorder's bookkeeping), never the pump's batches: the loop and
the pump never wait on it, whatever the clients do (server/live/bridge.py).

The channels and their JSON schemas are the MCAP export's (``channel_schemas``), and the
samples are encoded by the same :class:`SignalEncoder`, so a live message and the record's
message of the same sample are the same bytes (docs/records.md). What is live and what is
only in the record:

- ``/flexarm/signals``: the newest sample at each tick (the stream's rate), not every sample,
  published ``HOLD_S`` after it was read: the identification windows reach the server through
  the pump a little after the samples, and a sample's ``identifying`` needs them (held, it is
  the record's value unless the pump lags by more than ``HOLD_S``).
- ``/flexarm/identifications``: a window once it has ended (its update, its failure, the next
  window, the run's end).
- ``/flexarm/events``: ``identification_start``, ``identification_failed``, ``omega0_update``
  (with the controller's coefficients) and ``run_end``. Parameter and payload changes, residual
  mismatches and emergency stops are in the record and its MCAP only (the loop reports them
  in the run's summary).
"""

from __future__ import annotations

import collections
import json
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_core import COLUMNS
from flexarm_core.gpi import inner_gains, outer_gains, transfer_functions
from server.jsonsafe import json_safe
from server.lab import Lab
from server.live.protocol import Channel
from server.records.export_mcap import SignalEncoder, channel_schemas

SIGNALS, EVENTS, IDENTIFICATIONS = "/flexarm/signals", "/flexarm/events", "/flexarm/identifications"
#: How long a sample is held before it is published [s]: the pump's period (server/rt/engine.py
#: PUMP_PERIOD_S), the longest an idle pump takes to look; an event wakes it at once.
HOLD_S = 0.1


@dataclass(frozen=True)
class LiveMessage:
    """One message to publish: its ``topic``, log time [ns since the run's start], JSON payload."""

    topic: str
    log_time_ns: int
    payload: bytes


def live_channels() -> list[Channel]:
    """The MCAP export's topics and schemas, as advertised channels (ids from 1, in topic order)."""
    return [Channel(id=i, topic=topic, schema_name=schema["title"], schema=json.dumps(schema))
            for i, (topic, schema) in enumerate(channel_schemas().items(), start=1)]


def _ns(t: float) -> int:
    return round(t * 1e9)  # as the MCAP export: half to even


def _json(obj: dict[str, Any]) -> bytes:
    return json.dumps(json_safe(obj)).encode()


class LabSampler:
    """Turns successive looks at a :class:`Lab` into :class:`LiveMessage` s; one caller (the bridge's thread)."""

    def __init__(self, lab: Lab, *, hold_s: float = HOLD_S) -> None:
        self.lab = lab
        self.hold_s = hold_s
        self.encoder = SignalEncoder()
        self._serial = -1
        self._reset()

    def _reset(self) -> None:
        self._last_t: float | None = None  # the newest sample read
        self._held: collections.deque[tuple[float, dict[str, float]]] = collections.deque()  # (read at, sample)
        self._starts_sent = 0  # windows whose identification_start went out
        self._updates_sent: set[int] = set()  # windows whose omega0_update / failure went out
        self._failed_at: dict[int, float] = {}  # live, a failure is seen at a tick (the record has its time)
        self._windows_ended = 0  # windows published on the identifications channel
        self._run_ended = False

    def poll(self) -> list[LiveMessage]:
        """Messages for everything new since the last call (empty before the first run)."""
        latest = self.lab.engine.latest()
        if latest is None:
            return []
        serial = int(latest["serial"])
        if serial != self._serial:
            self._serial = serial
            self._reset()
        ended = self._run_is_over(serial)
        if ended is not None and not self._run_ended:  # read again: its last sample is in the ring by now
            again = self.lab.engine.latest()
            latest = again if again is not None and int(again["serial"]) == serial else latest
        t = latest["t"]
        out: list[LiveMessage] = []
        now = time.monotonic()
        if t != self._last_t:
            self._held.append((now, latest))
            self._last_t = t
        windows = list(self.lab.identifications)  # replaced, never mutated, by the pump
        self._window_events(windows, t, out)
        while self._held and (ended is not None or now - self._held[0][0] >= self.hold_s):
            out.append(self._signal(self._held.popleft()[1], windows))
        out.extend(self._closed_windows(windows, t, run_over=ended is not None))
        if ended is not None and not self._run_ended:
            self._run_ended = True
            out.append(LiveMessage(EVENTS, _ns(t), _json({"t": t, "type": "run_end", **ended})))
        return out

    # ---- pieces ----
    def _signal(self, latest: dict[str, float], windows: list[dict[str, Any]]) -> LiveMessage:
        t = latest["t"]
        ends = [self._end(k, w) for k, w in enumerate(windows)]
        identifying = any(float(w["t_start"]) <= t and (end is None or t < end[0]) for w, end in zip(windows, ends,
                                                                                                      strict=True))
        row = [latest[name] for name in COLUMNS] + [float(identifying), float(math.isfinite(latest["omega0_estimate"]))]
        payload = next(self.encoder.encode(np.array([row])))
        return LiveMessage(SIGNALS, _ns(t), payload)

    def _window_events(self, windows: list[dict[str, Any]], t: float, out: list[LiveMessage]) -> None:
        for k in range(self._starts_sent, len(windows)):
            w = windows[k]
            out.append(LiveMessage(EVENTS, _ns(float(w["t_start"])), _json(
                {"t": w["t_start"], "type": "identification_start", "reason": w["reason"]})))
        self._starts_sent = len(windows)
        for k, w in enumerate(windows):
            if k in self._updates_sent:
                continue
            if w.get("t_update") is not None and w.get("accepted"):
                self._updates_sent.add(k)
                omega0 = float(w["omega0_estimate"])
                out.append(LiveMessage(EVENTS, _ns(float(w["t_update"])), _json(
                    {"t": w["t_update"], "type": "omega0_update", "omega0": omega0,
                     "controller": self._controller(omega0)})))
            elif w.get("failure") is not None:
                self._updates_sent.add(k)
                self._failed_at[k] = t
                out.append(LiveMessage(EVENTS, _ns(t), _json(
                    {"t": t, "type": "identification_failed", "reason": w["failure"]})))

    def _controller(self, omega0: float) -> dict[str, Any]:
        """The controller after a retune to ``omega0``, for the run's poles (as the MCAP's events)."""
        config = self.lab.run_config
        ctrl = config.controller
        return transfer_functions(outer_gains(omega0, ctrl.outer_pole),
                                  inner_gains(ctrl.inner_pole, config.plant.A, config.plant.B))

    def _closed_windows(self, windows: list[dict[str, Any]], t: float, *, run_over: bool) -> list[LiveMessage]:
        out = []
        for k in range(self._windows_ended, len(windows)):
            w = windows[k]
            end = self._end(k, w)
            if end is None and k + 1 < len(windows):
                end = (float(windows[k + 1]["t_start"]), "next")
            if end is None and run_over:
                end = (t, "run_end")
            if end is None:
                break  # still open: it and the later ones wait
            self._windows_ended = k + 1
            msg = {"t_start": w["t_start"], "t_end": end[0], "ended_by": end[1], "reason": w["reason"],
                   "t_update": w.get("t_update"), "omega0_estimate": w.get("omega0_estimate"),
                   "accepted": bool(w.get("accepted")), "failure": w.get("failure")}
            out.append(LiveMessage(IDENTIFICATIONS, _ns(end[0]), _json(msg)))
        return out

    def _run_is_over(self, serial: int) -> dict[str, Any] | None:
        """``{status, fault_reason}`` once ``serial``'s record is closed, else None."""
        if self._run_ended:
            return {}
        run_id = self.lab.recorder.run_id_of(serial)
        if run_id is None or self.lab.recorder.is_open(run_id):
            return None
        meta = self.lab.store.metadata(run_id) or {}
        return {"status": meta.get("status"), "fault_reason": meta.get("fault_reason")}

    def _end(self, k: int, w: dict[str, Any]) -> tuple[float, str] | None:
        """When and how window ``k`` ended, from what it says itself (update or failure), or None."""
        if w.get("t_update") is not None:
            return float(w["t_update"]), "update"
        if k in self._failed_at:
            return self._failed_at[k], "failure"
        return None

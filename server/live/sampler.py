"""What the live Foxglove bridge publishes: the lab's newest sample and what changed since the last look.

:class:`LabSampler` reads what ``GET /api/state`` and the dashboard read (the loop's shared
memory through :meth:`Engine.latest`, the identification windows the pump keeps in
``LabService.identifications``, the recorder's bookkeeping), never the pump's batches: the loop and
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
- ``/flexarm/events``, in the MCAP's schema: ``identification_start``, ``identification_failed``,
  ``omega0_update`` (with the controller's coefficients, after the run's pole changes),
  ``param_change`` (each entry of the record's param_log.json, which the lab writes when a
  change reaches the loop, with its run time), ``payload_change`` (simulated arm: seen as a
  change of the true omega0 between two looks, at the first sample with the new one, so up to
  one tick late; ``tip_mass`` = c / (omega0_true^2 L^2); ``reason`` ``scheduled`` for the run's
  payload.change_time, else ``command``; a PATCH of plant.tip_mass is its ``param_change`` only,
  as in the record) and ``run_end`` (``status`` and
  ``fault_reason``: a fault or an emergency stop ends the run there). Residual mismatches (the
  ratio) and the emergency stop's own event are in the record and its MCAP only (the loop
  reports them in the run's summary); live, a residual re-identification shows as its
  ``identification_start`` with reason ``residual``.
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
from flexarm_core.control.tuning import transfer_functions_at
from server.jsonsafe import json_safe
from server.lab import LabService
from server.live.protocol import Channel
from server.records.atomic import read_json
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


def _same_mass(a: float, b: float) -> bool:
    # 1e-9 relative: far above the rounding of c / (omega0^2 L^2) (~1e-15), far below any real payload
    return abs(a - b) <= 1e-9 * abs(b)


def _json(obj: dict[str, Any]) -> bytes:
    return json.dumps(json_safe(obj)).encode()


class LabSampler:
    """Turns successive looks at a :class:`LabService` into :class:`LiveMessage` s; one caller (the bridge's thread)."""

    def __init__(self, lab: LabService, *, hold_s: float = HOLD_S) -> None:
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
        self._params_sent: set[str] = set()  # param_log.json entries published (as JSON text)
        self._payloads: list[tuple[float, float, float]] = []  # payload changes published: (t before, t, tip mass)
        self._param_log_stamp: tuple[int, int] | None = None  # (mtime ns, size) of param_log.json last read
        self._tip_mass: float | None = None  # the simulated arm's tip mass at the last look [kg]
        self._look_t: float | None = None  # the sample time of the last look [s]
        self._param_log: list[dict[str, Any]] = []  # the open record's param_log.json as last read
        self._mass_changes: list[tuple[float, float, float, float]] = []  # (seen at, t before, t, tip mass)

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
            self._observe_payload(latest)
        windows = list(self.lab.identifications)  # replaced, never mutated, by the pump
        self._payload_events(out, now=now, run_over=ended is not None)
        self._param_events(serial, out)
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

    def _observe_payload(self, latest: dict[str, float]) -> None:
        """Note a change of the simulated arm's tip mass (from its true omega0) since the last look.

        A stiffness or length change alone moves omega0, not the mass: no change. Whether it was
        a payload change or a PATCH of plant.tip_mass (a ``param_change`` of its own, as in the
        record) is decided ``hold_s`` later, once the lab has logged such a PATCH."""
        w, t = latest["omega0_true"], latest["t"]
        before_t, self._look_t = self._look_t, t
        if not math.isfinite(w) or w <= 0.0:  # a real arm: no true omega0
            return
        plant = self.lab.run_config.plant
        tip_mass = plant.stiffness / (w * w * plant.length * plant.length)  # eq 5 solved for m
        before, self._tip_mass = self._tip_mass, tip_mass
        if before is not None and not _same_mass(tip_mass, before) and before_t is not None:
            self._mass_changes.append((time.monotonic(), before_t, t, tip_mass))

    def _payload_events(self, out: list[LiveMessage], *, now: float, run_over: bool) -> None:
        """A ``payload_change`` for each held mass change that no logged PATCH of plant.tip_mass explains."""
        while self._mass_changes and (run_over or now - self._mass_changes[0][0] >= self.hold_s):
            _, after, t, tip_mass = self._mass_changes.pop(0)
            patched = any(after < float(entry["t"]) <= t and _same_mass(float(value), tip_mass)
                          for entry in self._param_log
                          for key, value in (entry.get("changes") or {}).items() if key == "plant.tip_mass")
            if patched:
                continue
            self._payloads.append((after, t, tip_mass))
            payload = self.lab.run_config.payload  # the change the run has scheduled, if any (session.py)
            due = payload.change_time
            scheduled = due is not None and after < due - 1e-9 <= t and _same_mass(payload.new_tip_mass, tip_mass)
            out.append(LiveMessage(EVENTS, _ns(t), _json({"t": t, "type": "payload_change", "tip_mass": tip_mass,
                                                          "reason": "scheduled" if scheduled else "command"})))

    def _param_events(self, serial: int, out: list[LiveMessage]) -> None:
        """A ``param_change`` for each new entry of the open record's param_log.json (read when it changed).

        Only while the record is open: the lab logs there each PATCH that reached the loop; at the
        run's end the loop's own log replaces it, which also lists payload changes (published here
        as ``payload_change``, as the record's MCAP does)."""
        run_id = self.lab.recorder.run_id_of(serial)
        if run_id is None or not self.lab.recorder.is_open(run_id):
            return
        path = self.lab.store.runs_dir / run_id / "param_log.json"
        try:
            stat = path.stat()
        except OSError:
            return
        stamp = (stat.st_mtime_ns, stat.st_size)
        if stamp == self._param_log_stamp:
            return
        try:
            entries = read_json(path)
        except (OSError, ValueError):  # replaced atomically, so only a vanished record; the next tick retries
            return
        self._param_log_stamp = stamp
        self._param_log = entries
        for entry in entries:
            key = json.dumps(entry, sort_keys=True)
            if key in self._params_sent or self._repeats_payload(entry):
                continue
            self._params_sent.add(key)
            out.append(LiveMessage(EVENTS, _ns(float(entry["t"])), _json(
                {"t": entry["t"], "type": "param_change", "changes": entry.get("changes", {}),
                 "reason": entry.get("reason")})))

    def _repeats_payload(self, entry: dict[str, Any]) -> bool:
        """An entry of the loop's own log (it may replace the lab's as the run closes) that only repeats a
        published ``payload_change`` (the record's MCAP drops those too, export_source.py)."""
        changes = entry.get("changes") or {}
        if set(changes) != {"plant.tip_mass"}:
            return False
        t = float(entry["t"])
        return any(after < t <= seen and _same_mass(float(changes["plant.tip_mass"]), m)
                   for after, seen, m in self._payloads)

    def _controller(self, omega0: float) -> dict[str, Any]:
        """The controller after a retune to ``omega0``, for the run's poles (as the MCAP's events)."""
        config = self.lab.run_config
        return transfer_functions_at(config, omega0, self.lab.plans.table(config))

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

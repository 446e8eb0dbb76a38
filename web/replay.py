"""Replay of a recorded run through the same plots and 3D arm as live data.

:class:`ReplayClock` is pure time arithmetic: the run time shown is ``anchor + (now - anchor_wall)
* speed`` while playing, held while paused, clamped to the record's span. :class:`Replay` turns a
:class:`~web.records.RecordedRun` into what the dashboard's frame gives a browser's views for
live data: a :class:`~web.source.Snapshot` (the sample at the replay's time, the record's own
labels) and a telemetry window cut by the same :class:`~web.plots.TelemetryBuffer` the live run
fills. Nothing here calls viser; the frame thread owns a browser's Replay.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core import Config, ParamError, config_from_nested
from flexarm_core.control.tuning import PoleTable, pole_table, transfer_functions_at
from web.plots import TelemetryBuffer
from web.records import RecordedRun
from web.source import TELEMETRY_COLUMNS, ControllerView, FloatArray, Identification, Snapshot

#: The speeds a browser can choose (x recorded time); the clock takes any value in the range.
SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0)
MIN_SPEED, MAX_SPEED = SPEEDS[0], SPEEDS[-1]


def check_speed(speed: float) -> float:
    """``speed`` if finite and in [0.25, 10], else ValueError naming the range."""
    if not (isinstance(speed, int | float) and math.isfinite(speed) and MIN_SPEED <= speed <= MAX_SPEED):
        raise ValueError(f"replay speed must be in [{MIN_SPEED:g}, {MAX_SPEED:g}] x, got {speed!r}")
    return float(speed)


class ReplayClock:
    """Run time (s) of a replay of ``duration_s`` s, driven by a monotonic wall clock ``now_s`` (s).

    Starts playing at run time 0 at ``now_s``. ``play()`` at the end starts again from 0.
    """

    def __init__(self, duration_s: float, *, now_s: float, speed: float = 1.0) -> None:
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration must be a finite number of s >= 0, got {duration_s!r}")
        self.duration_s = float(duration_s)
        self.speed = check_speed(speed)
        self.playing = True
        self._anchor_t = 0.0
        self._anchor_wall = now_s

    def position(self, now_s: float) -> float:
        """The run time shown at ``now_s`` (s), in [0, duration]."""
        if not self.playing:
            return self._anchor_t
        t = self._anchor_t + (now_s - self._anchor_wall) * self.speed
        return min(max(t, 0.0), self.duration_s)

    def ended(self, now_s: float) -> bool:
        """True once the shown time has reached the record's end."""
        return self.position(now_s) >= self.duration_s

    def _anchor(self, t: float, now_s: float) -> None:
        self._anchor_t, self._anchor_wall = t, now_s

    def set_speed(self, speed: float, *, now_s: float) -> None:
        """Change the speed from now on; the shown time does not jump."""
        speed = check_speed(speed)
        self._anchor(self.position(now_s), now_s)
        self.speed = speed

    def pause(self, *, now_s: float) -> None:
        self._anchor(self.position(now_s), now_s)
        self.playing = False

    def play(self, *, now_s: float) -> None:
        """Resume (from 0 when at the end)."""
        t = self.position(now_s)
        self._anchor(0.0 if t >= self.duration_s else t, now_s)
        self.playing = True

    def seek(self, t_s: float, *, now_s: float) -> None:
        """Show run time ``t_s`` (s) next; ValueError outside [0, duration]."""
        if not (isinstance(t_s, int | float) and math.isfinite(t_s) and 0.0 <= t_s <= self.duration_s):
            raise ValueError(f"seek time must be in [0, {self.duration_s:g}] s, got {t_s!r}")
        self._anchor(float(t_s), now_s)


def _config(params: dict[str, Any]) -> Config | None:
    """The record's start configuration (None if its parameters do not parse: another version)."""
    try:
        return config_from_nested(params)
    except (ParamError, KeyError, TypeError, ValueError):
        return None


def _controller(config: Config, omega0: float, table: PoleTable | None) -> ControllerView:
    """The GPI's coefficients tuned with ``omega0`` (rad/s) under ``config`` (its outer-pole ``table``)."""
    A, B = config.plant.A, config.plant.B
    tfs = transfer_functions_at(config, omega0, table)
    return {"outer": {"num": tfs["outer"]["num"], "den": tfs["outer"]["den"]},
            "inner": {"num": tfs["inner"]["num"], "den": tfs["inner"]["den"]},
            "feedforward": {"inv_A": 1.0 / A, "B_over_A": B / A, "inv_omega0_sq": 1.0 / (omega0 * omega0)}}


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


class Replay:
    """One browser's replay of ``run``: the snapshot and telemetry window at the clock's time."""

    def __init__(self, run: RecordedRun, *, now_s: float, speed: float = 1.0) -> None:
        self.run = run
        self.clock = ReplayClock(run.duration_s, now_s=now_s, speed=speed)
        # the record is already decimated to at most MAX_REPLAY_ROWS (web/records.py): all of it
        # fits at full resolution, so the buffer is sized to it rather than to a live hour
        self.buffer = TelemetryBuffer(raw_samples=max(len(run.columns["t"]), 1), max_bins=2)
        self.buffer.clear(self.run_id)
        self._fed = 0  # rows of the record given to the buffer
        self._t = run.columns["t"]
        self._config = _config(run.params)
        #: the record's outer-pole table, built once for the replay (None: no limit, or no config)
        self._table = pole_table(self._config) if self._config is not None else None

    @property
    def run_id(self) -> str:
        return f"replay:{self.run.summary['run_id']}"

    def advance(self, now_s: float) -> float:
        """Feed the buffer up to the clock's time (from the start after a backward seek); returns
        that time (s)."""
        t_now = self.clock.position(now_s)
        upto = int(np.searchsorted(self._t, t_now + 1e-9, side="right"))
        if upto < self._fed:  # went back: the buffer starts again
            self.buffer.clear(self.run_id)
            self._fed = 0
        if upto > self._fed:
            chunk = {name: self.run.columns[name][self._fed:upto] for name in TELEMETRY_COLUMNS}
            self.buffer.extend(upto - 1, chunk)
            self._fed = upto
        return t_now

    def window(self, window_s: float) -> dict[str, FloatArray]:
        """The plots' window (s) of what has been replayed, cut as the live one."""
        return self.buffer.window(window_s)

    def _identifications_until(self, t: float) -> list[Identification]:
        """The windows started by run time ``t`` (s), an update not yet reached shown as pending."""
        out: list[Identification] = []
        for w in self.run.identifications:
            if w["t_start"] > t + 1e-9:
                break
            done = w["t_update"] is not None and w["t_update"] <= t + 1e-9
            out.append({"t_start": w["t_start"], "t_update": w["t_update"] if done else None,
                        "omega0_estimate": w["omega0_estimate"] if done else None})
        return out

    def snapshot(self, live: Snapshot) -> Snapshot:
        """The live snapshot with everything about the shown run replaced by the record's at the
        replayed sample (``live`` keeps only what is not the run's: the backend's loop timing)."""
        cols, k = self.run.columns, max(0, self._fed - 1)
        labels = self.run.labels
        empty = self._fed == 0

        def at(name: str) -> float:
            return float(cols[name][k]) if not empty else math.nan

        omega0_used = at("omega0_used")
        if not math.isfinite(omega0_used):
            omega0_used = labels["omega0_initial"]
        t = at("t") if not empty else 0.0
        estimate = _finite(at("omega0_estimate"))
        controller = (_controller(self._config, omega0_used, self._table)
                      if self._config is not None and math.isfinite(omega0_used) and omega0_used > 0 else None)
        return {
            **live,
            "phase": "running" if self._fed < len(self._t) else "stopped",
            "mode": labels["mode"], "run_id": self.run_id, "t": t,
            "theta_m": at("theta_m") if not empty else 0.0, "theta_t": at("theta_t") if not empty else 0.0,
            "theta_t_ref": at("theta_t_ref") if not empty else 0.0, "u": at("u") if not empty else 0.0,
            "omega0_estimate": estimate, "omega0_used": omega0_used,
            "omega0_true": _finite(at("omega0_true")), "omega0_initial": labels["omega0_initial"],
            "estimator_status": "ready" if estimate is not None else "not_ready",
            "identifications": self._identifications_until(t),
            "controller": controller if controller is not None else live["controller"],
            "backend": self.run.backend, "fault_reason": None,
            "params": self.run.params,
            "scenario": labels["scenario"] or "",
            "run": labels,
        }

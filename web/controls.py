"""Operator controls, one set per browser, so each browser can be operator or viewer.

Every control only enqueues a command with ``source.send`` (GUI callbacks run on viser's
thread pool); the values shown are synced back from the source's snapshot, so all
browsers and the REST API see one state. Which controls are enabled follows from the
phase, the backend and the operator flag (:func:`enabled_controls`, pure).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import viser

from flexarm_core import PARAM_SPECS
from flexarm_core.run.lifecycle import allowed
from flexarm_core.run.session import fixed_during_run
from web.payload_note import PayloadAtRest
from web.source import MODES, Command, DashboardSource, Mode, Phase, Snapshot, StartCommand

#: After a browser moves a control, snapshot values do not overwrite it for this long (s),
#: so a slider being dragged does not jump back while the source catches up.
HOLD_OFF_S = 1.0


@dataclass(frozen=True)
class ParamControl:
    """A slider for one dotted parameter key; ``low``/``high`` is the slider span in the label's
    unit (clipped to the key's PARAM_SPECS range); :attr:`live`: it may change while a run is going.
    The slider shows the parameter times ``scale`` (the label's unit over the key's SI unit), so
    its number box shows a few digits of a small quantity (issue 11, finding 6: "0.0000:" for
    1e-5 N m), and the command carries the SI value the API takes."""

    key: str
    label: str
    low: float
    high: float
    step: float
    folder: str = "Parameters"
    scale: float = 1.0

    @property
    def live(self) -> bool:
        """The core's rule (:func:`flexarm_core.run.session.fixed_during_run`), but for the tip mass,
        whose mid-run change is the payload control's ("Change payload now", simulated arm only)."""
        return fixed_during_run(self.key) is None and self.key not in NEXT_RUN_ONLY

    def span(self) -> tuple[float, float]:
        """Slider span (label's unit) within the allowed range of ``PARAM_SPECS[key]``."""
        spec = PARAM_SPECS[self.key]
        assert spec.low is not None and spec.high is not None
        return max(self.low, spec.low * self.scale), min(self.high, spec.high * self.scale)


#: sliders that set the next run's value only, though the core would take a change mid-run
NEXT_RUN_ONLY = frozenset({"plant.tip_mass"})

PARAM_CONTROLS: tuple[ParamControl, ...] = (
    ParamControl("plant.tip_mass", "tip mass (kg)", 0.005, 0.2, 0.0005),
    ParamControl("controller.omega0_initial", "ω0 guess (rad/s)", 2.0, 40.0, 0.1),
    ParamControl("controller.outer_pole", "outer pole a (rad/s)", 1.0, 60.0, 0.5),
    ParamControl("controller.inner_pole", "inner pole p (rad/s)", 20.0, 450.0, 1.0),
    ParamControl("estimator.delta", "Δ freeze (s)", 0.05, 2.0, 0.01),
    ParamControl("sensors.torque_noise_std", "gauge noise (µN m)", 0.0, 100.0, 0.5, scale=1e6),
    # run setup: what a demo needs without a script (issue 11, finding 7)
    ParamControl("run.duration", "duration (s)", 0.5, 120.0, 0.5, folder="Run setup"),
    ParamControl("trajectory.moves", "number of moves", 1, 40, 1, folder="Run setup"),
    ParamControl("trajectory.amplitude", "amplitude (rad)", -3.2, 3.2, 0.05, folder="Run setup"),
)
#: Dropdowns of choice parameters, (dotted key, label); the options are PARAM_SPECS[key].choices.
CHOICE_CONTROLS: tuple[tuple[str, str], ...] = (("estimator.method", "method"),)

BUTTONS = ("start", "stop", "reset", "estop", "payload", "reidentify")
#: "repeat for demos": how a started run repeats (the page's own choice; every repeat is the same
#: start command, so its parameters go through PARAM_SPECS like any start).
REPEAT_CHOICES = ("once", "n times", "until stopped")
REPEAT_MAX = 1000


@dataclass
class RepeatPlan:
    """Start ``command`` again each time its run finishes, ``left`` more times (None: until stopped).

    Fed every snapshot (:meth:`step`). A run counts as finished when it stopped at its duration
    (within two samples); stopped earlier (the Stop button, from any browser or the API), a fault
    or an e-stop ends the plan, as does a run started by someone else.
    """

    command: StartCommand
    left: int | None
    duration_s: float
    sample_time_s: float
    previous_run: str | None = None  # the run that was shown when the command was sent
    run_id: str | None = None  # the run being repeated, once it shows as running
    over: bool = False

    def step(self, snap: Snapshot) -> StartCommand | None:
        """The command to send now (once per finished run), or None."""
        if self.over:
            return None
        if self.run_id is None:
            if snap["phase"] == "running" and snap["run_id"] != self.previous_run:
                self.run_id = snap["run_id"]
            elif snap["phase"] == "fault":
                self.over = True
            return None
        if snap["run_id"] != self.run_id or snap["phase"] == "fault":
            self.over = True
            return None
        if snap["phase"] != "stopped":
            return None
        finished = snap["t"] >= self.duration_s - 2.0 * self.sample_time_s - 1e-9
        if not finished or self.left == 0:
            self.over = True
            return None
        if self.left is not None:
            self.left -= 1
        self.previous_run, self.run_id = self.run_id, None
        return self.command


def enabled_controls(phase: Phase, *, operator: bool, backend: str) -> dict[str, bool]:
    """Which controls make sense now. Keys: the :data:`BUTTONS`, ``scenario``, ``mode``,
    ``payload_mass`` and every :data:`PARAM_CONTROLS` key. A viewer gets all False;
    the emergency stop is always available to an operator.

    The phase rules are :func:`flexarm_core.run.lifecycle.transition`'s (the loop and the fake
    source obey the same table): a control is enabled when its command is accepted and
    does something in ``phase``; only the backend and the live flag of a slider are added here.
    """
    simulated = backend == "simulated"
    state = {name: allowed(phase, name) for name in ("start", "stop", "reset", "estop", "reidentify")}
    state["payload"] = state["payload_mass"] = allowed(phase, "payload") and simulated
    state["scenario"] = state["mode"] = allowed(phase, "scenario")  # both choose the next run
    for control in PARAM_CONTROLS:
        state[control.key] = allowed(phase, "params") and (phase != "running" or control.live)
    for key, _label in CHOICE_CONTROLS:
        state[key] = allowed(phase, "params") and phase != "running"
    return {k: (v and operator) for k, v in state.items()}


_SCALES = {c.key: c.scale for c in PARAM_CONTROLS}


def slider_value(key: str, raw: Any) -> float | int:
    """The parameter a slider showing ``raw`` (its label's unit) means, in the key's SI unit and
    typed as its PARAM_SPECS kind (an int parameter gets an int)."""
    if PARAM_SPECS[key].kind == "int":
        return round(float(raw))
    scale = _SCALES.get(key, 1.0)
    return float(raw) if scale == 1.0 else float(raw) / scale


def shown_value(key: str, value: Any) -> float:
    """What the slider of ``key`` shows for the parameter ``value`` (SI): ``value`` times its scale."""
    return float(value) * _SCALES.get(key, 1.0)


def nested_value(params: dict[str, dict[str, Any]], key: str) -> Any:
    """``params["plant"]["tip_mass"]`` for ``key = "plant.tip_mass"`` (None if absent)."""
    group, name = key.split(".", 1)
    return params.get(group, {}).get(name)


def nested(key: str, value: Any) -> dict[str, dict[str, Any]]:
    """``{"plant": {"tip_mass": value}}`` for ``key = "plant.tip_mass"``."""
    group, name = key.split(".", 1)
    return {group: {name: value}}


class ClientControls:
    """The control folder of one browser (built in ``gui``, that client's GUI API)."""

    def __init__(self, gui: viser.GuiApi, source: DashboardSource, *, operator: bool, order: float,
                 hidden: tuple[str, ...] = ()) -> None:
        self._source = source
        self._hidden = hidden  # parameter keys with no slider (a seat's hidden tip mass)
        self._lock = threading.Lock()
        self._edited_at: dict[str, float] = {}
        self._plan_next: RepeatPlan | None = None
        self.operator = operator
        snap = source.snapshot()
        with gui.add_folder("Run", order=order):
            self._viewer_note = gui.add_markdown(
                "*Viewer mode: controls are read-only.*", visible=not operator
            )
            self._buttons: dict[str, viser.GuiButtonHandle] = {
                "start": gui.add_button("Start", color="green", icon=viser.Icon.PLAYER_PLAY),
                "stop": gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP),
                "reset": gui.add_button("Reset", icon=viser.Icon.REFRESH),
            }  # the e-stop lives in web/safety.py's bar, above everything, never scrolled away
            # the presets, and the lab's own defaults under the name the status gives them ("custom")
            # while they are no preset's: the dropdown shows what the status calls the next run
            self._presets = tuple(source.scenarios() or [snap["scenario"]])
            self.scenario = gui.add_dropdown("Scenario", self._scenario_options(snap["scenario"]),
                                             initial_value=snap["scenario"])
            self.mode = gui.add_dropdown("Mode", MODES, initial_value=snap["mode"])
        self.params: dict[str, viser.GuiSliderHandle[float]] = {}
        self.choices: dict[str, viser.GuiDropdownHandle[str]] = {}
        with gui.add_folder("Run setup", order=order + 0.05):
            for key, label in CHOICE_CONTROLS:
                spec = PARAM_SPECS[key]
                current = nested_value(snap["params"], key)
                self.choices[key] = gui.add_dropdown(
                    label, spec.choices, initial_value=current if current in spec.choices else spec.choices[0],
                    hint=spec.doc)
            self._add_sliders(gui, snap, "Run setup")
            self.repeat = gui.add_dropdown("repeat", REPEAT_CHOICES, initial_value="once",
                                           hint="For demos: run the same setup again when a run finishes; "
                                           "Stop (or an e-stop) ends the repeats")
            self.repeats = gui.add_number("repeats", 3, min=1, max=REPEAT_MAX, step=1,
                                          hint="how many more runs after the first ('n times')")
        self.plan: RepeatPlan | None = None
        with gui.add_folder("Parameters", order=order + 0.1):
            self._add_sliders(gui, snap, "Parameters")
        with gui.add_folder("During the run", order=order + 0.2):
            spec = PARAM_SPECS["payload.new_tip_mass"]
            new_mass = nested_value(snap["params"], "payload.new_tip_mass")
            self.payload_mass = gui.add_number(
                "new tip mass (kg)", float(new_mass if new_mass is not None else 0.055),
                min=spec.low, max=spec.high, step=0.0005, hint=spec.doc,
            )
            self._buttons["payload"] = gui.add_button("Change payload now", icon=viser.Icon.WEIGHT)
            self._buttons["reidentify"] = gui.add_button("Re-identify", icon=viser.Icon.ZOOM_QUESTION)
            self.payload_note = gui.add_html("")
            self._payload_at_rest = PayloadAtRest()
        self._wire()
        self.sync(snap)

    def _add_sliders(self, gui: viser.GuiApi, snap: Snapshot, folder: str) -> None:
        for control in PARAM_CONTROLS:
            if control.folder != folder or control.key in self._hidden:
                continue
            low, high = control.span()
            value = nested_value(snap["params"], control.key)
            value = low if value is None else min(max(shown_value(control.key, value), low), high)
            self.params[control.key] = gui.add_slider(
                control.label, low, high, control.step, value, hint=PARAM_SPECS[control.key].doc
            )

    # -- commands (thread pool) -------------------------------------------------------
    def _payload(self) -> None:  # viser's thread pool: only enqueue
        if self.operator:
            self._payload_at_rest.pressed()
        self._send({"type": "payload", "tip_mass": float(self.payload_mass.value)})

    def _scenario_options(self, current: str) -> tuple[str, ...]:
        return self._presets if current in self._presets else (*self._presets, current)

    def _send(self, command: Command) -> None:
        if self.operator:  # a viewer's browser could still post events; ignore them
            self._source.send(command)

    def _start_command(self) -> Command:
        params: dict[str, dict[str, Any]] = {}
        for key, handle in self.params.items():
            group, name = key.split(".", 1)
            params.setdefault(group, {})[name] = slider_value(key, handle.value)
        for key, choice in self.choices.items():
            group, name = key.split(".", 1)
            params.setdefault(group, {})[name] = str(choice.value)
        mode: Mode = "fast" if self.mode.value == "fast" else "realtime"
        # not a preset (the lab's own defaults): "" starts from them as they are, under no scenario's name
        scenario = str(self.scenario.value) if self.scenario.value in self._presets else ""
        return {"type": "start", "scenario": scenario, "params": params, "mode": mode}

    def _start(self) -> None:
        command = self._start_command()
        self._plan_next = self.repeat_plan(command)
        self._send(command)

    def repeat_plan(self, command: Command) -> RepeatPlan | None:
        """The plan the page's repeat controls make for ``command`` (None: run once)."""
        choice = str(self.repeat.value)
        if choice not in REPEAT_CHOICES[1:] or command["type"] != "start":
            return None
        try:
            times = min(max(int(self.repeats.value), 1), REPEAT_MAX)  # a forged value is clipped
        except (TypeError, ValueError):
            times = 1
        duration = float(command["params"]["run"]["duration"])  # the page's Run setup always sends it
        # the sample time comes from the snapshot when the plan is taken up (_repeat)
        return RepeatPlan(command, None if choice == "until stopped" else times, duration, 0.0)

    def _wire(self) -> None:
        b = self._buttons
        b["start"].on_click(lambda _: self._start())
        b["stop"].on_click(lambda _: self._send({"type": "stop"}))
        b["reset"].on_click(lambda _: self._send({"type": "reset"}))
        b["reidentify"].on_click(lambda _: self._send({"type": "reidentify"}))
        b["payload"].on_click(
            lambda _: self._payload()
        )

        @self.scenario.on_update
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client is not None:
                self._touch("scenario")
                if self.scenario.value in self._presets:  # the defaults' own name loads nothing
                    self._send({"type": "select_scenario", "scenario": str(self.scenario.value)})

        for key, handle in self.params.items():
            handle.on_update(self._param_callback(key, handle))
        for key, choice in self.choices.items():
            choice.on_update(self._param_callback(key, choice))

    def _param_callback(self, key: str, handle: Any) -> Any:
        def on_update(event: viser.GuiEvent[Any]) -> None:
            if event.client is None:  # our own sync from the snapshot
                return
            self._touch(key)
            value = str(handle.value) if key in self.choices else slider_value(key, handle.value)
            # the server validates it against PARAM_SPECS (a refused value changes nothing)
            self._send({"type": "set_params", "params": nested(key, value)})

        return on_update

    def _touch(self, name: str) -> None:
        with self._lock:
            self._edited_at[name] = time.monotonic()

    def _recently_edited(self, name: str) -> bool:
        with self._lock:
            return time.monotonic() - self._edited_at.get(name, -math.inf) < HOLD_OFF_S

    # -- sync (dashboard thread) ------------------------------------------------------
    def sync(self, snap: Snapshot) -> None:
        """Enable/disable for the phase and show the source's values; sends only changes.
        Then the repeat plan: starts the next run when the last one finished."""
        self._repeat(snap)
        state = enabled_controls(snap["phase"], operator=self.operator, backend=snap["backend"])
        for name, button in self._buttons.items():
            _set_disabled(button, not state[name])
        _set_disabled(self.scenario, not state["scenario"])
        _set_disabled(self.mode, not state["mode"])
        _set_disabled(self.payload_mass, not state["payload_mass"])
        if self._viewer_note.visible == self.operator:
            self._viewer_note.visible = not self.operator
        note = self._payload_at_rest.text(snap)
        if self.payload_note.content != note:
            self.payload_note.content = note
        for key, handle in self.params.items():
            _set_disabled(handle, not state[key])
            value = nested_value(snap["params"], key)
            if value is not None and not self._recently_edited(key):
                low, high = (handle.min, handle.max)
                clipped = min(max(shown_value(key, value), low), high)
                if not math.isclose(clipped, handle.value, rel_tol=1e-9, abs_tol=1e-12):
                    assign_value(handle, clipped)
        for key, choice in self.choices.items():
            _set_disabled(choice, not state[key])
            current = nested_value(snap["params"], key)
            if current in choice.options and current != choice.value and not self._recently_edited(key):
                assign_value(choice, current)
        if not self._recently_edited("scenario"):
            options = self._scenario_options(snap["scenario"])
            if tuple(self.scenario.options) != options:
                self.scenario.options = options
            if self.scenario.value != snap["scenario"]:
                assign_value(self.scenario, snap["scenario"])


    def _repeat(self, snap: Snapshot) -> None:
        """Take a plan made by Start (viser's thread) and step it (dashboard thread)."""
        with self._lock:
            plan, self._plan_next = self._plan_next, None
        if plan is not None:
            plan.previous_run = snap["run_id"]
            plan.sample_time_s = float(nested_value(snap["params"], "run.sample_time") or 0.0)
            self.plan = plan
        if self.plan is not None:
            command = self.plan.step(snap)
            if command is not None:
                self._send(command)
            if self.plan.over:
                self.plan = None


def _set_disabled(handle: Any, disabled: bool) -> None:
    if handle.disabled != disabled:
        handle.disabled = disabled


def assign_value(handle: Any, value: Any) -> None:
    """``handle.value = value``: viser's generic ``value`` property types as read-only for mypy.
    Callbacks see ``event.client is None`` for such server-side assignments."""
    handle.value = value

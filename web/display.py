"""One browser's view: its own plots, its own scene and its own display settings.

What a viewer changes ("deflection ×", "plot window") is that browser's only: each client
gets a :class:`ClientView` built in its own GUI and scene. A browser can send any number
for a slider (viser does not clamp what comes in, a forged message sent NaN and 1e308), so
the frame thread reads every value through :func:`display_value` and writes a corrected
one back; GUI callbacks write nothing.

The browser's layout is its own too: when its 3D canvas changes size (a first camera message,
a resized window, the projector view) the frame thread re-frames the camera so the whole rig,
the tip disc at any angle included, sits in the canvas above the floating e-stop panel
(:func:`web.scene.fit_camera`; issue 11, finding 6: the disc at 0 deg was cut off at 1366 px).
The "projector view" switch (per browser) widens the plots, makes the ω0 plot tall and the
readouts and the status large, for a class at the back of a room.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import viser

from web.controls import assign_value
from web.page_script import run_js
from web.plots import DEFAULT_WINDOW_S, MAX_WINDOW_S, PLOT_HEIGHT_PX, Plots
from web.safety import SAFETY_HEIGHT_PX
from web.scene import RigScene, fit_camera
from web.scope_panel import ScopePanel
from web.scroll import ScrollBack
from web.source import Snapshot

#: Canvas height covered by the floating e-stop panel (web/safety.py floats it 12 px above the bottom).
SAFETY_BOTTOM_PX = SAFETY_HEIGHT_PX + 12
PANEL_WIDTH_PX = 560  # the plots' panel, docked right; web/plots.py PLOT_WIDTH_PX is what is left of it for a plot
#: The page sends its camera (with the canvas size) whenever the 3D canvas's drawing buffer
#: changes size. viser 1.1 sends it only from a ResizeObserver on the canvas's CSS box, which can
#: run before the renderer resizes the buffer (it reports the old size) and not again after. Asks
#: from the server (a field-of-view nudge 0.3, 1 and 3 s after the projector switch, which this
#: replaces) came before a slowed page's last resize: the Safety panel stayed floated for a size
#: the page no longer had, over the Display labels. The renderer sets the buffer's width and
#: height attributes, so a MutationObserver on them reports the size the page settles on, however
#: late (``__viserMutable``: viser 1.1's page internals, exposed for its own E2E tests; web/gate.py
#: pins the version).
CANVAS_SIZE_JS = """(() => {
  if (window.__flexarmCanvasSize) return;
  window.__flexarmCanvasSize = true;
  let watched = null;
  const watch = () => {
    const mutable = window.__viserMutable, canvas = mutable && mutable.canvas;
    if (canvas && canvas !== watched) {
      watched = canvas;
      new MutationObserver(() => mutable.sendCamera && mutable.sendCamera())
        .observe(canvas, {attributes: true, attributeFilter: ['width', 'height']});
      mutable.sendCamera && mutable.sendCamera();
    }
  };
  watch();
  setInterval(watch, 1000);  // the page's canvas may not exist yet, or be re-created
})();"""
#: The projector view: plots panel width (px), ω0 plot height (px) and the readouts' CSS.
PROJECTOR_WIDTH_PX = 760
PROJECTOR_OMEGA0_HEIGHT_PX = 2 * PLOT_HEIGHT_PX
PROJECTOR_CSS = (
    "<style>"
    "[data-testid=readout]{font-size:1.6em !important;line-height:1.35}"
    "[data-testid=readout] b{font-size:1.25em}"
    "[data-testid=phase]{font-size:1.5em}"
    "[data-testid=run-labels]{font-size:1.15em}"
    "</style>"
)


@dataclass(frozen=True)
class DisplaySetting:
    """A display slider: label, range, step and default (``low``..``high`` in its unit)."""

    label: str
    low: float
    high: float
    step: float
    default: float
    hint: str

    def check(self, value: float) -> float:
        """``value`` if finite and in range, else ValueError naming the range."""
        if not (math.isfinite(value) and self.low <= value <= self.high):
            raise ValueError(f"{self.label}: {value!r} is outside [{self.low:g}, {self.high:g}]")
        return value


EXAGGERATION = DisplaySetting("deflection ×", 1.0, 20.0, 0.5, 5.0,
                              "Multiplies the beam's drawn bend (θt − θm); the tip disc and the reference stay at "
                              "their true angles on the ring; 1 = true scale")
WINDOW_S = DisplaySetting("plot window (s)", 1.0, MAX_WINDOW_S, 0.5, DEFAULT_WINDOW_S, "Rolling window of the plots")


def display_value(raw: Any, setting: DisplaySetting, *, last: float) -> float:
    """What to use for a slider that says ``raw``: clipped into the range; ``last`` (the value
    in use) if it is not a finite number."""
    try:
        value = float(raw)
    except (TypeError, ValueError):
        return last
    if not math.isfinite(value):
        return last
    return min(max(value, setting.low), setting.high)


@dataclass
class ClientView:
    """The plots panel, the Display folder and the rig scene of one browser. Built in the
    connect callback; after that only the frame thread touches it."""

    plots: Plots
    exaggeration_slider: viser.GuiSliderHandle[float]
    window_slider: viser.GuiSliderHandle[float]
    scene: RigScene
    scope: ScopePanel
    client: viser.ClientHandle
    panel: Any
    projector_box: viser.GuiCheckboxHandle
    projector_css: viser.GuiHtmlHandle
    exaggeration: float = EXAGGERATION.default
    window_s: float = WINDOW_S.default
    projector: bool = False
    last_pose: tuple[float, ...] = ()
    last_plot_key: tuple[object, ...] = field(default_factory=tuple)
    scroll: ScrollBack | None = None
    framed_for: tuple[int, int] = (0, 0)  # the canvas size (px) the camera was last framed for

    @classmethod
    def build(cls, client: viser.ClientHandle, *, exaggeration: float, window_s: float) -> ClientView:
        gui = client.gui
        panel = gui.add_panel()
        with panel.add_tab("Plots", viser.Icon.CHART_LINE):
            plots = Plots(gui, sync_key=f"flexarm-plots-{client.client_id}")  # this browser's zoom only
            scope = ScopePanel(client, plots)
            with gui.add_folder("Display (this browser)"):
                sliders = [gui.add_slider(s.label, s.low, s.high, s.step, value, hint=s.hint)
                           for s, value in ((EXAGGERATION, exaggeration), (WINDOW_S, window_s))]
                scroll = ScrollBack.build(gui)
                projector = gui.add_checkbox("projector view", False,
                                             hint="Large readouts and status, a tall ω0 plot (this browser only)")
                css = gui.add_html("")
        panel.dock_right()
        panel.set_width(PANEL_WIDTH_PX)
        run_js(client, CANVAS_SIZE_JS)
        return cls(plots=plots, exaggeration_slider=sliders[0], window_slider=sliders[1], scene=RigScene(client),
                   scope=scope, client=client, panel=panel, projector_box=projector, projector_css=css,
                   exaggeration=exaggeration, window_s=window_s, scroll=scroll)

    def read_settings(self) -> None:
        """Take the sliders' values and the projector switch (frame thread); a bad slider value
        is replaced in the page too. Then frame the rig if the canvas changed size."""
        self.set_projector(bool(self.projector_box.value))
        self.frame_rig()
        for name, slider, setting in (("exaggeration", self.exaggeration_slider, EXAGGERATION),
                                      ("window_s", self.window_slider, WINDOW_S)):
            raw = slider.value
            value = display_value(raw, setting, last=getattr(self, name))
            if not (isinstance(raw, int | float) and raw == value):
                assign_value(slider, value)
            setattr(self, name, value)

    def tick_scope(self, snap: Snapshot) -> bool:
        """Run this browser's scope actions (frame thread); True while its plots may take new
        data (not paused). A resume draws the live window at the next plot frame."""
        if self.scope.tick(snap):
            self.last_plot_key = ()
        return not self.scope.paused

    def window_end(self, *, run_id: str | None, t_end: float) -> float | None:
        """Where this browser's plot window ends (run time in s), None for live (web/scroll.py)."""
        if self.scroll is None:
            return None
        return self.scroll.end(run_id=run_id, t_end=t_end, window_s=self.window_s)

    def set(self, *, exaggeration: float | None = None, window_s: float | None = None) -> None:
        """Set this browser's settings (frame thread; values already checked)."""
        if exaggeration is not None:
            assign_value(self.exaggeration_slider, exaggeration)
            self.exaggeration = exaggeration
        if window_s is not None:
            assign_value(self.window_slider, window_s)
            self.window_s = window_s

    def set_projector(self, on: bool) -> None:
        """Switch this browser's projector view (frame thread): wider plots, tall ω0 plot, large text."""
        if on == self.projector:
            return
        if bool(self.projector_box.value) != on:
            assign_value(self.projector_box, on)
        self.panel.set_width(PROJECTOR_WIDTH_PX if on else PANEL_WIDTH_PX)
        self.plots.omega0.height = PROJECTOR_OMEGA0_HEIGHT_PX if on else PLOT_HEIGHT_PX
        self.projector_css.content = PROJECTOR_CSS if on else ""
        self.projector = on  # last: a reader on another thread that sees the flag sees the view switched

    def frame_rig(self) -> None:
        """Re-frame the camera on the whole rig when the browser's canvas changed size (frame thread).

        The size comes from the browser's camera messages (none yet: nothing to do). A viewer's own
        orbit and zoom are kept until the canvas changes size again.
        """
        camera = self.client.camera
        try:
            size = (int(camera.image_width), int(camera.image_height))
        except AssertionError:  # viser: no camera message from this browser yet
            return
        if min(size) <= 0 or size == self.framed_for:
            return
        self.framed_for = size
        position, look_at = fit_camera(*size, bottom_px=SAFETY_BOTTOM_PX)
        with self.client.atomic():  # viser: position moves look_at along; look_at after it stays put
            camera.position = tuple(position)
            camera.look_at = tuple(look_at)

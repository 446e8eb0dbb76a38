"""Scroll back over the whole run, per browser: a "window end" slider and a "Live" button.

The slider runs from the window's width (the run's first window) to the run's latest time
(rounded up to a whole second, so it is re-sent at most once a second). At its right end
the plots follow the run ("live"); drag it anywhere else and the plots show the window
ending there while the run goes on; "Live" (or dragging back to the right end) follows
again. A new run starts live.

Like the other display settings, the value a browser sends is read by the frame thread and
checked here (web/display.py: a forged NaN or 1e308 is replaced); the button's callback only
raises a flag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import viser

from web.controls import assign_value

END_LABEL = "window end (s)"
LIVE_LABEL = "Live"
END_STEP_S = 0.1


@dataclass
class ScrollBack:
    """One browser's scroll-back state (frame thread only, but for the button's flag)."""

    end_slider: viser.GuiSliderHandle[float]
    live_button: viser.GuiButtonHandle
    live: bool = True
    end_s: float = 0.0  # the anchored window end while not live
    low_s: float = 0.0  # the slider's min as last sent (the window's width: the first window)
    top_s: float = 1.0  # the slider's max as last sent
    sent: float = 1.0  # the slider's value as last sent
    run_id: str | None = None
    go_live: bool = False  # set by the button's callback

    @classmethod
    def build(cls, gui: viser.GuiApi) -> ScrollBack:
        slider = gui.add_slider(END_LABEL, 0.0, 1.0, END_STEP_S, 1.0,
                                hint="Scroll back over the whole run; at the right end the plots follow the run")
        button = gui.add_button(LIVE_LABEL, icon=viser.Icon.PLAYER_TRACK_NEXT,
                                hint="Follow the run again (the window ends at the newest sample)")
        scroll = cls(end_slider=slider, live_button=button)
        button.on_click(lambda _event: setattr(scroll, "go_live", True))
        return scroll

    def end(self, *, run_id: str | None, t_end: float, window_s: float) -> float | None:
        """Where this browser's window ends (s of run time), None for live. Reads the slider,
        follows the run on it while live, and writes back a value that was out of range."""
        low = float(window_s)  # the earliest end: the run's first window
        # At least one step above low: a slider with min == max puts its handle at 0/0 = NaN %, drawn
        # at the left end (issue 11 finding 6) while the value is the right end (live).
        top = float(max(math.ceil(t_end) if math.isfinite(t_end) else 0.0, low + END_STEP_S))
        raw = self.end_slider.value
        try:
            value = float(raw)
        except (TypeError, ValueError):
            value = math.nan
        if run_id != self.run_id:  # a new run: its window is live
            self.run_id, self.live, self.go_live = run_id, True, False
        elif self.go_live:
            self.live, self.go_live = True, False
        elif value != self.sent:  # moved in the browser
            if math.isfinite(value):
                self.live = value >= self.top_s - END_STEP_S / 2
                self.end_s = min(max(value, low), top)
            if not (math.isfinite(value) and low <= value <= self.top_s):
                self._send(self.top_s if self.live else self.end_s)  # a value the slider cannot hold
        if low != self.low_s:
            self.end_slider.min = low
            self.low_s = low
            self.end_s = max(self.end_s, low)
        if top != self.top_s:
            self.end_slider.max = top
            self.top_s = top
        want = top if self.live else self.end_s
        if want != self.sent:
            self._send(want)
        return None if self.live else self.end_s

    def _send(self, value: float) -> None:
        if type(self.end_slider.value) is not float:  # viser casts to the held value's type: a forged str
            self.end_slider._impl.value = math.nan  # (NaN equals nothing: the float is then sent)
        assign_value(self.end_slider, value)
        self.sent = value

"""Scroll back over the whole run, per browser: a "window end" slider and a "Live" button.

The slider runs from 0 to the run's latest time (rounded up to a whole second, so it is re-sent
at most once a second) or the window's width, whichever is later; an end before the window's
width shows the run's first window (the value is written back), and while the whole run fits
the window there is nothing to scroll back to: the slider is disabled. At its right end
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
    first_s: float = 0.0  # the earliest window end: the window's width (the run's first window)
    top_s: float = 1.0  # the slider's max as last sent
    sent: float = 1.0  # the slider's value as last sent
    run_id: str | None = None
    go_live: bool = False  # set by the button's callback

    @classmethod
    def build(cls, gui: viser.GuiApi) -> ScrollBack:
        slider = gui.add_slider(END_LABEL, 0.0, 1.0, END_STEP_S, 1.0, disabled=True,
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
        # the slider's min is 0 and the window is >= 1 s: min < max, so its handle is drawn where
        # its value is (a slider with min == max draws it at 0/0 = NaN %, the left end)
        top = float(max(math.ceil(t_end) if math.isfinite(t_end) else 0.0, low))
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
        if low != self.first_s:
            self.first_s = low
            self.end_s = max(self.end_s, low)
        if top != self.top_s:
            self.end_slider.max = top
            self.top_s = top
        if self.end_slider.disabled != (top <= low):  # the run fits the window: nothing to scroll to
            self.end_slider.disabled = top <= low
        want = top if self.live else self.end_s
        if want != self.sent:
            self._send(want)
        return None if self.live else self.end_s

    def _send(self, value: float) -> None:
        if type(self.end_slider.value) is not float:  # viser casts to the held value's type: a forged str
            self.end_slider._impl.value = math.nan  # (NaN equals nothing: the float is then sent)
        assign_value(self.end_slider, value)
        self.sent = value

"""What the page says after "Change payload now" pressed with the arm at rest.

The estimator identifies omega0 from a move's excitation and the residual monitor judges the
model only while the arm moves (docs/records.md: ``residual_ratio`` is NaN with too little
motion), so a tip mass changed at rest is not re-identified until something moves the arm: the
run's next move (the monitor can then see the mismatch and re-identify) or Re-identify. Until
then the page says so, instead of showing the old omega0 as if nothing had happened.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

from web.source import Snapshot

#: The tip reference still for this long (s) means the arm is at rest: during a move the
#: reference changes at every sample (2 ms), the dashboard reads it at 30 Hz.
REST_S = 0.2


@dataclass
class PayloadAtRest:
    """One browser's note; :meth:`pressed` from the button's callback, :meth:`text` per frame."""

    run_id: str | None = None
    ref: float = math.nan
    ref_moved_t: float = -math.inf  # run time the reference last changed
    _pressed: bool = False
    changed_t: float | None = None  # run time of a payload change made at rest, not moved since

    def pressed(self) -> None:  # viser's thread pool: a flag only
        self._pressed = True

    def text(self, snap: Snapshot) -> str:
        """The note for ``snap`` (frame thread): "" unless a payload changed at rest is waiting."""
        if snap["run_id"] != self.run_id:
            self.run_id, self.ref, self.ref_moved_t, self.changed_t = snap["run_id"], math.nan, snap["t"], None
        if snap["theta_t_ref"] != self.ref:
            self.ref, self.ref_moved_t = snap["theta_t_ref"], snap["t"]
        if self._pressed:
            self._pressed = False
            at_rest = snap["phase"] == "running" and snap["t"] - self.ref_moved_t >= REST_S
            self.changed_t = snap["t"] if at_rest else None
        if self.changed_t is None:
            return ""
        started = any(i["t_start"] >= self.changed_t for i in snap["identifications"])
        if started or self.ref_moved_t > self.changed_t or snap["phase"] != "running":
            self.changed_t = None  # the arm moved (or a window opened, or the run ended): nothing waits
            return ""
        return ('<div style="font-size:0.85em;color:#e67700" data-testid="payload-note">'
                + html.escape(f"Payload changed at t = {self.changed_t:.2f} s with the arm at rest: nothing "
                              "excites it, so ω0 is not re-identified yet. The next move lets the estimator "
                              "and the residual monitor see the change (or press Re-identify during one).")
                + "</div>")

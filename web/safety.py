"""What an operator must see and reach at all times: the e-stop and the FAULT / STALE /
DISCONNECTED banner, in a panel of their own floating over the 3D view (it never scrolls away).

The e-stop goes straight to ``source.send`` (the sources give it a path of its own, behind
no other command) from the button and from the Esc and Space keys (:data:`ESTOP_KEY_JS`). The banner:

- FAULT with its reason, from the snapshot;
- STALE when a run is "running" but no new sample came for :data:`STALE_S` (the dashboard
  thread decides it, :class:`Freshness`);
- the page decides the rest by itself, because a dead server sends nothing: the banner is
  re-sent every :data:`HEARTBEAT_S` with a CSS animation that reveals "STALE: no update
  from the server for ... s" unless it is replaced in time, and a "DISCONNECTED" line is
  shown by CSS while viser's client marks the GUI disconnected (it sets
  ``pointer-events: none`` on the GUI's wrapper, viser 1.1; web/gate.py pins the version).
"""

from __future__ import annotations

import html
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import viser

from flexarm_core.run.lifecycle import allowed
from web.page_script import run_js
from web.source import DashboardSource, EstopCommand, Snapshot

log = logging.getLogger(__name__)

#: A running run with no new sample for this long is shown STALE (s). The loop publishes
#: every 2 ms and the dashboard reads at 30 Hz, so 1 s without a sample is not jitter.
STALE_S = 1.0
#: The page shows STALE by itself when the banner was not re-sent for this long (s).
PAGE_STALE_S = 3.0
HEARTBEAT_S = 0.5
ESTOP_LABEL = "EMERGENCY STOP (Esc / Space)"
SAFETY_WIDTH_PX = 400  # fits the 3D view between the docked panels at 1366 px
SAFETY_X_PX = 72  # from the 3D view's left edge: clear of the axes gizmo
SAFETY_MIN_WIDTH_PX = 240  # the button's label on one line
SAFETY_HEIGHT_PX = 170  # the tab strip, one banner line, the button and two lines on its keys

_STYLE = (
    "<style>"
    "@keyframes flexarm-stale{to{opacity:1;max-height:4em}}"
    ".flexarm-page-stale{opacity:0;max-height:0;overflow:hidden;"
    f"animation:flexarm-stale 0s linear {PAGE_STALE_S:g}s forwards}}"
    ".flexarm-disconnected{display:none}"
    'div[style*="pointer-events: none"] .flexarm-disconnected{display:block}'
    'div[style*="pointer-events: none"] .flexarm-page-stale{display:none}'
    ".flexarm-banner{color:#fff;font-weight:700;padding:6px 10px;border-radius:4px;margin:2px 0}"
    "</style>"
)


@dataclass(frozen=True)
class EstopPress:
    """Who pressed a dashboard e-stop: the browser's viser client id and its role then, and
    when (Unix time, s)."""

    client_id: int
    role: str
    at_s: float

    @property
    def who(self) -> str:
        return f"browser {self.client_id} ({self.role})"


@dataclass
class Freshness:
    """Whether a running run's data still comes: remembers when ``last_seq`` last moved."""

    last_seq: int = -1
    moved_at_s: float = -math.inf
    run_id: str | None = None

    def banner(self, snap: Snapshot, *, last_seq: int, now_s: float) -> tuple[str, str] | None:
        """("FAULT", reason) / ("STALE", text) / None for the frame at ``now_s`` (monotonic s)."""
        if snap["run_id"] != self.run_id or last_seq != self.last_seq:
            self.run_id, self.last_seq, self.moved_at_s = snap["run_id"], last_seq, now_s
        if snap["phase"] == "fault":
            return "FAULT", snap["fault_reason"] or "fault (no reason given)"
        age = now_s - self.moved_at_s
        if snap["phase"] == "running" and age > STALE_S:
            return "STALE", f"no new data from the loop for {age:.1f} s (limit {STALE_S:g} s): what is shown is old"
        return None


def banner_html(banner: tuple[str, str] | None, *, beat: int) -> str:
    """The banner block: the server's banner (if any), and the page's own STALE and
    DISCONNECTED lines. ``beat`` changes at every heartbeat so the page re-creates the
    block and restarts its stale timer."""
    parts = [_STYLE, f'<div data-beat="{beat}" style="width:100%">']
    if banner is not None:
        kind, text = banner
        colour = "#c92a2a" if kind == "FAULT" else "#e67700"
        parts.append(f'<div class="flexarm-banner" style="background:{colour}" data-testid="banner">'
                     f"{kind}: {html.escape(text)}</div>")
    parts.append('<div class="flexarm-banner flexarm-disconnected" style="background:#495057" '
                 'data-testid="banner-disconnected">DISCONNECTED: the dashboard server does not answer; '
                 "nothing shown here is live</div>")
    parts.append('<div class="flexarm-banner flexarm-page-stale" style="background:#e67700" '
                 f'data-testid="banner-page-stale">STALE: no update from the server for {PAGE_STALE_S:g} s</div>')
    parts.append("</div>")
    return "".join(parts)


#: The e-stop keys, one listener on the window in the capture phase (it sees a key before any
#: control does) that clicks the e-stop button (the same path and operator check as a click):
#:
#: - Esc stops, except while a dropdown is open (that Esc only closes it) or a text box is being
#:   typed in (that Esc only leaves the box): closing a widget must never fault the arm, and a
#:   second Esc then stops;
#: - Space stops whatever has the focus except a text box or an open dropdown (where it types or
#:   picks): a focused button never gets the Space, so Space can never start or change anything.
#:
#: It is the only key path: viser's command hotkey would fire on the Esc that closes a dropdown.
#: A disabled button leaves the key to the page.
ESTOP_KEY_JS = """(() => {
  if (window.__flexarmEstopKey) return;
  window.__flexarmEstopKey = true;
  const TEXT_TYPES = ['text', 'number', 'search', 'email', 'password', 'tel', 'url', ''];
  const typing = (el) => !!el && (el.isContentEditable || el.tagName === 'TEXTAREA' ||
    (el.tagName === 'INPUT' && !el.readOnly && TEXT_TYPES.includes(el.type) &&
     el.getAttribute('aria-haspopup') !== 'listbox'));  // a closed dropdown's input is not typed in
  const dropdownOpen = () => !!document.querySelector('[aria-haspopup="listbox"][aria-expanded="true"]') ||
    [...document.querySelectorAll('[role="listbox"]')].some(l => l.offsetParent !== null);
  let swallowSpaceUp = false;
  window.addEventListener('keydown', (event) => {
    const esc = event.key === 'Escape', space = event.key === ' ';
    if (!(esc || space) || event.ctrlKey || event.metaKey || event.altKey) return;
    const button = [...document.querySelectorAll('button')].find(b => b.innerText.trim() === __LABEL__);
    if (!button || button.disabled) return;
    const active = document.activeElement;
    if (dropdownOpen()) return;  // the dropdown takes the key: Esc closes it, Space picks
    if (typing(active)) {
      if (esc) { active.blur(); event.preventDefault(); event.stopImmediatePropagation(); }
      return;  // Space types
    }
    event.stopImmediatePropagation();
    event.preventDefault();
    if (space) swallowSpaceUp = true;  // a focused button clicks on Space's keyup
    if (!event.repeat) button.click();
  }, true);
  window.addEventListener('keyup', (event) => {
    if (event.key !== ' ' || !swallowSpaceUp) return;
    swallowSpaceUp = false;
    event.stopImmediatePropagation();
    event.preventDefault();
  }, true);
})();""".replace("__LABEL__", json.dumps(ESTOP_LABEL))

#: What the Safety panel says about the keys (the page's help for them).
KEYS_HELP = ("Esc or Space: emergency stop. An Esc that closes a dropdown or leaves a text box "
             "only does that; Space in them types or picks.")


class SafetyBar:
    """One browser's banner and e-stop, in a panel docked above the main panel."""

    def __init__(self, client: viser.ClientHandle, source: DashboardSource, *, operator: bool,
                 on_estop: Callable[[EstopPress], None] | None = None) -> None:
        gui = client.gui
        self._source = source
        self.client_id = client.client_id
        self.operator = operator  # the role shown and recorded; every session may press the e-stop
        self._on_estop = on_estop
        self.panel = gui.add_panel()
        with self.panel.add_tab("Safety", viser.Icon.ALERT_OCTAGON):
            self.banner = gui.add_html(banner_html(None, beat=0))
            self.estop = gui.add_button(ESTOP_LABEL, color="red", icon=viser.Icon.ALERT_OCTAGON,
                                        hint=f"0 V at once, in every state. {KEYS_HELP}")
            self.keys_help = gui.add_html('<div style="font-size:0.75em;line-height:1.2" data-testid="keys-help">'
                                          f"{html.escape(KEYS_HELP)}</div>")
        # floating over the 3D view's bottom edge, clear of the docked panels (no scrolling of a
        # panel takes it away), of viser's notifications (top-left) and of the axes gizmo
        self.panel.float(x=SAFETY_X_PX, y=-12, width=SAFETY_WIDTH_PX, height=SAFETY_HEIGHT_PX)
        self._floated_for: tuple[float, float] = (SAFETY_X_PX, SAFETY_WIDTH_PX)
        # in the command palette, with no hotkey of its own (ESTOP_KEY_JS is the key path)
        self.hotkey = gui.add_command("Emergency stop", description="0 V at once (also the red button, Esc, Space)",
                                      icon=viser.Icon.ALERT_OCTAGON)
        self.estop.on_click(lambda _: self._estop())
        self.hotkey.on_trigger(lambda _: self._estop())
        run_js(client, ESTOP_KEY_JS)
        self._last_beat = -1
        self._last_banner: tuple[str, str] | None = None

    def _estop(self) -> None:  # viser's thread pool: only enqueue
        # any session's: a viewer who sees the arm go wrong must be able to stop it
        press = EstopPress(client_id=self.client_id, role="operator" if self.operator else "viewer",
                           at_s=time.time())
        command: EstopCommand = {"type": "estop", "by": press.who}
        self._source.send(command)
        log.warning("emergency stop pressed on the dashboard by %s", press.who)
        if self._on_estop is not None:
            self._on_estop(press)

    def fit(self, canvas_width_px: int) -> None:
        """Keep the panel inside the 3D view ``canvas_width_px`` wide (frame thread): the docked
        panels' labels stay uncovered when they widen (the projector view at 1366 px leaves the
        view 282 px, where a 400 px panel at 72 px covered the plots panel's Display folder)."""
        width = float(max(SAFETY_MIN_WIDTH_PX, min(SAFETY_WIDTH_PX, canvas_width_px - 16)))
        x = float(max(8, min(SAFETY_X_PX, canvas_width_px - width - 8)))
        if (x, width) != self._floated_for:
            self._floated_for = (x, width)
            self.panel.float(x=x, y=-12, width=width, height=SAFETY_HEIGHT_PX)

    def sync(self, snap: Snapshot, *, banner: tuple[str, str] | None, frame: int, frame_rate_hz: float = 30.0) -> None:
        """Enable the e-stop (every session's), refresh the banner (frame thread)."""
        disabled = not allowed(snap["phase"], "estop")
        if self.estop.disabled != disabled:
            self.estop.disabled = disabled
        if self.hotkey.disabled != disabled:
            self.hotkey.disabled = disabled
        beat = int(frame / (HEARTBEAT_S * frame_rate_hz))
        if beat != self._last_beat or banner != self._last_banner:
            self._last_beat, self._last_banner = beat, banner
            self.banner.content = banner_html(banner, beat=beat)

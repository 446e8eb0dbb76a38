"""The operator unlock of one browser: a password field and a button that ask a token checker.

The dashboard never holds the token: it gets ``check_token(candidate) -> bool`` and, on a
match, makes that one browser an operator. A wrong token changes nothing and says so.
The button's callback (viser's thread pool) only checks and records the outcome; the frame
thread shows it (:meth:`OperatorUnlock.apply`), so viser is called from one thread.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import viser

from web.controls import assign_value

TokenCheck = Callable[[str], bool]


class OperatorUnlock:
    """``Operator token`` field + ``Unlock controls`` button in ``gui`` (one client's GUI API)."""

    def __init__(self, gui: viser.GuiApi, check_token: TokenCheck, *, order: float) -> None:
        self._check = check_token
        self._lock = threading.Lock()
        self._outcome: bool | None = None  # the last attempt, not yet shown
        self._unlocked = False
        with gui.add_folder("Operator", order=order):
            self.field = gui.add_text("Operator token", initial_value="", hint="unlocks this browser's controls")
            self.button = gui.add_button("Unlock controls", icon=viser.Icon.LOCK_OPEN)
            self.message = gui.add_markdown("*Read-only until the operator token is entered.*")
        self.button.on_click(self._try)

    def _try(self, _event: Any) -> None:
        candidate = str(self.field.value)
        accepted = bool(candidate) and self._check(candidate)
        with self._lock:
            self._outcome = accepted

    def apply(self) -> bool:
        """Show the last attempt's outcome (frame thread); True once, when it unlocked."""
        with self._lock:
            outcome, self._outcome = self._outcome, None
        if outcome is None or self._unlocked:
            return False
        assign_value(self.field, "")  # the typed token does not stay in the page
        if not outcome:
            self.message.content = "*Wrong token: controls stay read-only.*"
            return False
        self._unlocked = True
        self.message.content = "**Operator**: controls unlocked in this browser."
        self.button.disabled = True
        self.field.disabled = True
        return True

"""The operator unlock of one browser: a password field and a button that ask a token checker.

The dashboard never holds the token: it gets ``check_token(candidate) -> bool`` and, on a
match, makes that one browser an operator. A wrong token changes nothing and says so.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from web.controls import assign_value

TokenCheck = Callable[[str], bool]


class OperatorUnlock:
    """``Operator token`` field + ``Unlock controls`` button in ``gui`` (one client's GUI API);
    ``on_unlock()`` runs once the checker accepts what was typed."""

    def __init__(self, gui: viser.GuiApi, check_token: TokenCheck, on_unlock: Callable[[], None], *,
                 order: float) -> None:
        self._check = check_token
        self._on_unlock = on_unlock
        with gui.add_folder("Operator", order=order):
            self.field = gui.add_text("Operator token", initial_value="", hint="unlocks this browser's controls")
            self.button = gui.add_button("Unlock controls", icon=viser.Icon.LOCK_OPEN)
            self.message = gui.add_markdown("*Read-only until the operator token is entered.*")
        self.button.on_click(self._try)

    def _try(self, _event: Any) -> None:
        candidate = str(self.field.value)
        assign_value(self.field, "")  # the typed token does not stay in the page
        if candidate and self._check(candidate):
            self.message.content = "**Operator**: controls unlocked in this browser."
            self.button.disabled = True
            self.field.disabled = True
            self._on_unlock()
        else:
            self.message.content = "*Wrong token: controls stay read-only.*"

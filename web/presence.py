"""Who else is on the dashboard: each browser sees the sessions connected now, which of them
hold the controls (operators) and which only watch (viewers), itself marked "you". Every
session can press the e-stop (web/safety.py), so the line says that too."""

from __future__ import annotations

import html
from collections.abc import Sequence

#: (viser client id, holds the controls) of every connected browser, oldest first
Roster = tuple[tuple[int, bool], ...]


def presence_html(roster: Roster, *, you: int) -> str:
    """The "Sessions" block for browser ``you`` (its client id) of the connected ``roster``."""

    def names(ids: Sequence[int]) -> str:
        return ", ".join(f"browser {i}" + (" (you)" if i == you else "") for i in ids) or "nobody"

    operators = [i for i, operator in roster if operator]
    viewers = [i for i, operator in roster if not operator]
    count = f"{len(roster)} session{'s' if len(roster) != 1 else ''} connected"
    return ('<div style="font-size:0.85em" data-testid="presence">'
            f"<b>{html.escape(count)}</b> · controls held by: {html.escape(names(operators))}"
            + (f" · watching: {html.escape(names(viewers))}" if viewers else "")
            + "<br><small>any session can press the emergency stop; it is recorded whose</small></div>")

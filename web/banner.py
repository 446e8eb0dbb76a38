"""viser 1.1 prints a box with its own URL when a server starts (``rich.print`` of a Panel
titled "viser" in ``ViserServer.__init__``), with no option to turn it off. That URL has none
of the session secret the dashboard's gate asks for, so following it gives a 403: the one URL
to print is the one ``flexarm serve`` prints (or ``python -m web.dashboard`` prints its own).
:func:`no_viser_banner` drops that one box and lets everything else ``rich.print`` through."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import rich
from rich.panel import Panel

_LOCK = threading.Lock()


def _is_viser_banner(objects: tuple[Any, ...]) -> bool:
    return (len(objects) == 1 and isinstance(objects[0], Panel)
            and "viser" in str(objects[0].title or ""))


@contextmanager
def no_viser_banner() -> Iterator[None]:
    """Build a :class:`viser.ViserServer` inside this block to keep its start-up box off the
    terminal (``rich.print`` is wrapped while the block runs, under a lock, restored at once)."""
    with _LOCK:
        original = rich.print

        def filtered(*objects: Any, **kwargs: Any) -> None:
            if not _is_viser_banner(objects):
                original(*objects, **kwargs)

        rich.print = filtered
        try:
            yield
        finally:
            rich.print = original

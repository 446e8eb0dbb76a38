"""The groups tests/conftest.py hands out first are files that exist (a renamed file would
silently drop back to the end of the queue, where one long group makes the suite's tail)."""

from __future__ import annotations

from pathlib import Path

from tests.conftest import BROWSER_GROUP, LONGEST_FIRST

ROOT = Path(__file__).resolve().parents[1]


def test_every_longest_first_group_is_a_test_file() -> None:
    assert LONGEST_FIRST[0] == BROWSER_GROUP
    missing = [group for group in LONGEST_FIRST[1:] if not (ROOT / group).is_file()]
    assert missing == []

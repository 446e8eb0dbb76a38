"""Run ids: their name order is their start order, within one second too."""

from __future__ import annotations

import re
from pathlib import Path

from server.records.paths import RUN_ID_PATTERN
from server.records.store import RunStore, new_run_id


def test_ids_issued_in_one_second_sort_in_the_order_they_were_issued() -> None:
    issued = [new_run_id() for _ in range(2000)]  # far more than one a microsecond: the clock never repeats
    assert all(re.fullmatch(RUN_ID_PATTERN, run_id) for run_id in issued)
    assert len(set(issued)) == len(issued)
    assert sorted(issued) == issued  # with a random suffix, runs of one second sorted at random


def test_the_store_lists_the_newest_run_first(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    ids = [new_run_id() for _ in range(20)]
    for run_id in ids:
        (store.runs_dir / run_id).mkdir(parents=True)
    assert store.ids() == ids[::-1]

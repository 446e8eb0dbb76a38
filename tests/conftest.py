"""Suite-wide test set-up: how pytest-xdist shares the tests between its workers.

``bash scripts/test.sh`` runs the suite on two workers (``-n 2 --dist loadgroup``), all but the
tests marked ``timing`` (they assert the loop's lateness, missed periods, its CPU or a wall-clock
bound), which it runs afterwards in one process, alone. Every test is put in a group here: the
browser tests all in one (one headless Chromium at a time: two software-WebGL pages at once on
two cores slow each other past their timeouts), every other test in its file's group (a
module's server fixture is started once, on one worker). So the browser tests, which mostly wait
on runs in real time, overlap with the CPU-bound core and server tests instead of following them.

The groups are handed out in the order of the items (scripts/test.sh passes
``--no-loadscope-reorder``; xdist's default order is by test count, which put the three fuzzers,
files of 1-3 tests and 1.5-2 minutes each, last, so one of them ran alone at the end while the
other worker idled). The longest groups are put first here (LONGEST_FIRST), the rest follow in
collection order: small groups come last and even out the two workers' finish.

Hypothesis runs without its per-example deadline (200 ms by default): on two shared cores an
example can take longer for reasons that are not the code's, and the suite asserts no
wall-clock time (the speed targets are benchmarks, in bench/).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

settings.register_profile("flexarm", deadline=None)
settings.load_profile("flexarm")

BROWSER_GROUP = "browser"
#: the groups that take longest, longest first (the last CI runs on the 2-core machine: the 30
#: browser tests, then the schemathesis run, 100 s, the stateful fuzzer, 36-46 s, and the stateless
#: one, 25-72 s)
LONGEST_FIRST = (BROWSER_GROUP, "tests/server/test_schemathesis_all.py", "tests/server/test_fuzz_stateful.py",
                 "tests/server/test_fuzz_api.py")


def _group(item: pytest.Item) -> str:
    marker = item.get_closest_marker("xdist_group")
    assert marker is not None
    return str(marker.args[0] if marker.args else marker.kwargs["name"])


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            group = BROWSER_GROUP if item.get_closest_marker("browser") else item.nodeid.split("::", 1)[0]
            item.add_marker(pytest.mark.xdist_group(group))
    if os.environ.get("PYTEST_XDIST_WORKER"):  # one process keeps the files' order (and each module's fixtures)
        rank = {group: i for i, group in enumerate(LONGEST_FIRST)}
        items.sort(key=lambda item: rank.get(_group(item), len(rank)))  # stable: the rest keep their order

"""Suite-wide test set-up: how pytest-xdist shares the tests between its workers.

``bash scripts/test.sh`` runs the suite on two workers (``-n 2 --dist loadgroup``), all but the
tests marked ``timing`` (they assert the loop's lateness, missed periods, its CPU or a wall-clock
bound), which it runs afterwards in one process, alone. Every test is put in a group here: the
browser tests all in one (one headless Chromium at a time: two software-WebGL pages at once on
two cores slow each other past their timeouts), every other test in its file's group (a
module's server fixture is started once, on one worker). So the browser tests, which mostly wait
on runs in real time, overlap with the CPU-bound core and server tests instead of following them.

Hypothesis runs without its per-example deadline (200 ms by default): on two shared cores an
example can take longer for reasons that are not the code's, and the suite asserts no
wall-clock time (the speed targets are benchmarks, in bench/).
"""

from __future__ import annotations

import pytest
from hypothesis import settings

settings.register_profile("flexarm", deadline=None)
settings.load_profile("flexarm")

BROWSER_GROUP = "browser"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            group = BROWSER_GROUP if item.get_closest_marker("browser") else item.nodeid.split("::", 1)[0]
            item.add_marker(pytest.mark.xdist_group(group))

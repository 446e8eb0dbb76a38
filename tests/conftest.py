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

The browser tests share one Playwright driver and one headless Chromium (the ``shared_chromium``
fixture): a test's first browser is a fresh context in that Chromium, any further one a Chromium
of its own from the shared driver, as before (web.browser.Chromium says why). A driver and a
Chromium of a test's own took 21-26 s per browser at load 37, a context in the shared one 2.4-4 s.
They are started by the first browser test and closed after the last of a run of them (the
group is handed out whole), so no other test of the worker runs with Playwright's event loop
marked as running in its thread (asyncio.run would fail), and after a failed test, so a browser
left wedged by a timeout does not fail the ones after it.

One BLAS thread per test process, set here before numpy loads, as scripts/test.sh and the CLI set it: a
bare ``python -m pytest`` otherwise gave OpenBLAS its thread pool, whose wake-ups made each 5x5 matrix
exponential of a run's plan 8 ms of CPU instead of 25 us on two shared cores (the random-configuration
test of tests/core/test_feasibility.py took 128 s instead of 10 s).

Hypothesis runs without its per-example deadline (200 ms by default): on two shared cores an
example can take longer for reasons that are not the code's, and the suite asserts no
wall-clock time (the speed targets are benchmarks, in bench/).
"""

from __future__ import annotations

import os
from collections.abc import Generator
from typing import Any

import pytest
from hypothesis import settings

for _blas in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_blas, "1")  # none of the imports above loads numpy; the caller's value wins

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


class SharedChromium:
    """One Playwright and one Chromium (web.browser.launch_browser), started on first use."""

    def __init__(self) -> None:
        self._playwright: Any = None
        self._browser: Any = None

    def browser(self) -> Any:
        if self._browser is None or not self._browser.is_connected():  # a crashed one is replaced
            self.close()
            from playwright.sync_api import sync_playwright

            from web.browser import launch_browser

            self._playwright = sync_playwright().start()
            self._browser = launch_browser(self._playwright)
        return self._browser

    def close(self) -> None:
        browser, playwright, self._browser, self._playwright = self._browser, self._playwright, None, None
        try:
            if browser is not None and browser.is_connected():
                browser.close()
        finally:
            if playwright is not None:
                playwright.stop()


SHARED_CHROMIUM = pytest.StashKey[SharedChromium]()


def pytest_configure(config: pytest.Config) -> None:
    config.stash[SHARED_CHROMIUM] = SharedChromium()


@pytest.fixture
def shared_chromium(request: pytest.FixtureRequest) -> Any:
    """The browser a browser test opens its contexts in (``chromium(browser=...)``)."""
    from web.browser import chromium_available

    if not chromium_available():
        pytest.skip("needs /usr/bin/chromium and playwright")
    return request.config.stash[SHARED_CHROMIUM].browser()


FAILED = pytest.StashKey[bool]()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Generator[None, Any, Any]:
    report = yield
    if report.failed:
        item.stash[FAILED] = True
    return report


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> Generator[None, None, None]:
    try:
        return (yield)
    finally:  # after the test's fixtures: the browser outlives no run of browser tests, nor a failed one
        if nextitem is None or nextitem.get_closest_marker("browser") is None or item.stash.get(FAILED, False):
            item.config.stash[SHARED_CHROMIUM].close()

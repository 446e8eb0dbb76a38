"""Headless Chromium (Debian's ``chromium`` package) driven by Playwright, for the browser
tests and :mod:`web.screenshot`. Playwright's own browser download is not used."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

CHROMIUM_PATH = os.environ.get("FLEXARM_CHROMIUM", "/usr/bin/chromium")
_COMMON_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # a browser opened after another must not freeze the first one's animation frames (the
    # tests sample one page while a second browser connects)
    "--disable-backgrounding-occluded-windows",
    "--disable-renderer-backgrounding",
    "--disable-background-timer-throttling",
)
#: WebGL without a GPU, by software rasteriser (so the three.js canvas renders):
#: ``swiftshader``, Chromium's own (the tests' default), or ``llvmpipe``, Mesa's (Debian's
#: libgl1-mesa-dri, through ANGLE on EGL; bench/bench_dashboard.py measures both).
RENDERER_ARGS: dict[str, tuple[str, ...]] = {
    "swiftshader": ("--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"),
    "llvmpipe": ("--use-gl=angle", "--use-angle=gl-egl", "--ignore-gpu-blocklist"),
}
CHROMIUM_ARGS = _COMMON_ARGS + RENDERER_ARGS["swiftshader"]


def chromium_available() -> bool:
    """True when the browser binary and the Playwright package are both present."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return False
    return os.path.exists(CHROMIUM_PATH) or shutil.which(CHROMIUM_PATH) is not None


def launch_browser(playwright: Any) -> Any:
    """One Chromium process (SwiftShader WebGL, :data:`CHROMIUM_ARGS`) from ``playwright``, to
    open many contexts in, one after another: each has its own cookies, storage and renderer
    process. At load 34, a context in it took 1.9-2.5 s to a blank page, a Chromium of its own
    5.5-6.6 s (and 1.1-1.4 s to close), a Playwright driver of its own 6-7 s to start."""
    return playwright.chromium.launch(executable_path=CHROMIUM_PATH, headless=True, args=list(CHROMIUM_ARGS))


class Chromium:
    """Launches browsers from one Playwright instance; each :meth:`new_context` is a separate
    Chromium process with its own fresh profile (a "second browser", not a second tab). Given a
    ``browser`` (:func:`launch_browser`), the first context of the default renderer is opened in
    it instead, a fresh one too (cookies, storage, renderer process); the ones after it still get
    a Chromium each, from that browser's Playwright: in one browser, the pages would draw their
    software WebGL in one GPU process, each page's frames queued behind the others'."""

    def __init__(self, playwright: Any, *, width: int, height: int, renderer: str = "swiftshader",
                 browser: Any = None) -> None:
        self._renderer = renderer
        self._playwright = playwright
        self._browser = browser
        self._viewport = {"width": width, "height": height}
        self._opened: list[tuple[Any, str | None]] = []

    def new_context(self, *, renderer: str | None = None) -> Any:
        """A fresh browser context; call ``.new_page()`` on it. ``renderer``
        (:data:`RENDERER_ARGS`) overrides the launcher's for this browser."""
        renderer = renderer or self._renderer
        if renderer not in RENDERER_ARGS:
            raise ValueError(f"renderer {renderer!r} is not one of {sorted(RENDERER_ARGS)}")
        if self._browser is not None and renderer == "swiftshader" and not self._opened:  # its renderer
            context = self._browser.new_context(viewport=self._viewport)
            self._opened.append((context, None))
            return context
        profile = tempfile.mkdtemp(prefix="flexarm-chromium-")
        browser_type = self._browser.browser_type if self._browser is not None else self._playwright.chromium
        context = browser_type.launch_persistent_context(
            profile, executable_path=CHROMIUM_PATH, headless=True, args=[*_COMMON_ARGS, *RENDERER_ARGS[renderer]],
            viewport=self._viewport,
        )
        self._opened.append((context, profile))
        return context

    def close(self) -> None:
        """Close every browser opened here and delete their profiles."""
        for context, profile in reversed(self._opened):
            try:
                context.close()
            finally:
                if profile is not None:
                    shutil.rmtree(profile, ignore_errors=True)
        self._opened.clear()


@contextmanager
def chromium(*, width: int = 1600, height: int = 900, renderer: str = "swiftshader",
             browser: Any = None) -> Iterator[Chromium]:
    """Playwright with Debian's Chromium; browsers get a ``width`` x ``height`` px viewport and
    WebGL from ``renderer`` (:data:`RENDERER_ARGS`). With ``browser`` (:func:`launch_browser`),
    its contexts open in that browser (see :class:`Chromium`); on exit they close, it stays."""
    if browser is not None:
        launcher = Chromium(None, width=width, height=height, renderer=renderer, browser=browser)
        try:
            yield launcher
        finally:
            launcher.close()
        return
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        launcher = Chromium(pw, width=width, height=height, renderer=renderer)
        try:
            yield launcher
        finally:
            launcher.close()


@contextmanager
def chromium_context(*, width: int = 1600, height: int = 900, browser: Any = None) -> Iterator[Any]:
    """One fresh browser context (see :class:`Chromium`), closed on exit."""
    with chromium(width=width, height=height, browser=browser) as launcher:
        yield launcher.new_context()




def wait_for(predicate: Callable[[], object], *, timeout_s: float, what: str, poll_s: float = 0.05) -> None:
    """Poll ``predicate()`` every ``poll_s`` s until it is truthy; TimeoutError naming ``what``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(poll_s)


def wait_until_drawing(page: Any, *, fps: float = 20.0, timeout_s: float = 240.0) -> float:
    """Wait until ``page`` draws ``fps`` animation frames per second over 2 s; the wait in s.

    A fresh page in this headless Chromium (SwiftShader: WebGL without a GPU) first renders at
    1-2 frames per second for 5-30 s while it compiles three.js's shaders, and every message
    queues behind those frames: a measurement or a picture taken meanwhile shows a page that is
    behind the run, not the dashboard (bench/bench_dashboard.py measures the wait)."""
    page.evaluate("() => { if (window.__flexarmRaf !== undefined) return; window.__flexarmRaf = 0;"
                  " const tick = () => { window.__flexarmRaf += 1; requestAnimationFrame(tick); };"
                  " requestAnimationFrame(tick); }")
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        n0 = page.evaluate("window.__flexarmRaf")
        page.wait_for_timeout(2000)
        if (page.evaluate("window.__flexarmRaf") - n0) / 2.0 >= fps:
            return time.monotonic() - start
    raise TimeoutError(f"the page did not draw {fps:g} frames/s within {timeout_s:g} s")


#: Counts, per animation frame, how often the first uPlot's data array was replaced.
COUNT_PLOT_UPDATES_JS = """(seconds) => new Promise((resolve) => {
  const plots = Object.values(window.__viserTestpoints.uplots);
  let last = plots[0].chart.data[0], updates = 0, frames = 0;
  const t0 = performance.now();
  function tick() {
    frames += 1;
    const now = plots[0].chart.data[0];
    if (now !== last) { updates += 1; last = now; }
    const dt = (performance.now() - t0) / 1000;
    if (dt < seconds) { requestAnimationFrame(tick); return; }
    resolve({seconds: dt, plot_updates_per_s: updates / dt, animation_frames_per_s: frames / dt});
  }
  requestAnimationFrame(tick);
})"""

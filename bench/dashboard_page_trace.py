"""Where a running dashboard page spends its time in headless Chromium: a CDP trace.

    PYTHONPATH=$PWD python bench/dashboard_page_trace.py [--seconds 6] [--renderer swiftshader|llvmpipe]

Serves the dashboard over :class:`web.fake_source.FakeSource` (the payload-change scenario in
real time, 40 moves) on loopback, opens it in one browser, waits until the page draws, then
traces ``--seconds`` of the run (``devtools.timeline``, ``gpu``, ``viz``) and prints, as a share
of the traced wall time, the largest top-level durations on the renderer's main thread and in
the GPU process and the compositor, plus the page's animation frames per second. The figures
behind bench/RESULTS.md's "Dashboard" reading (where the browser's latency comes from).
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: tests/ and web/

from tests.web.test_dashboard_browser import open_dashboard
from web.browser import RENDERER_ARGS, chromium, wait_for, wait_until_drawing
from web.dashboard import start_dashboard
from web.fake_source import FakeSource

FRAMES_JS = ("() => { window.__f = 0; const t = () => { window.__f++; requestAnimationFrame(t); };"
             " requestAnimationFrame(t); }")


def _shares(events: list[dict[str, Any]], threads: dict[tuple[int, int], str], prefixes: tuple[str, ...],
            seconds: float, top: int) -> list[tuple[str, float]]:
    total: collections.Counter[str] = collections.Counter()
    for e in events:
        name = threads.get((e["pid"], e["tid"]), "")
        if name.startswith(prefixes) and e.get("ph") == "X" and "dur" in e:
            total[f"{name}: {e['name']}"] += e["dur"]
    return [(k, 100.0 * v / (seconds * 1e6)) for k, v in total.most_common(top)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--renderer", choices=sorted(RENDERER_ARGS), default="swiftshader")
    args = ap.parse_args()
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(width=1280, height=800, renderer=args.renderer) as browsers:
            page = open_dashboard(browsers.new_context(), handle.port)
            warm = wait_until_drawing(page, fps=20)
            source.send({"type": "start", "scenario": "payload-change", "mode": "realtime",
                         "params": {"run": {"duration": 60.0}, "trajectory": {"moves": 40}}})
            wait_for(lambda: source.snapshot()["phase"] == "running", timeout_s=30, what="the run to start")
            page.wait_for_timeout(2000)
            cdp = page.context.new_cdp_session(page)
            events: list[dict[str, Any]] = []
            done: list[bool] = []
            cdp.on("Tracing.dataCollected", lambda p: events.extend(p["value"]))
            cdp.on("Tracing.tracingComplete", lambda _p: done.append(True))
            page.evaluate(FRAMES_JS)
            cdp.send("Tracing.start", {"categories": "devtools.timeline,disabled-by-default-devtools.timeline,gpu,viz",
                                       "transferMode": "ReportEvents"})
            page.wait_for_timeout(1000 * args.seconds)
            frames = page.evaluate("window.__f")
            cdp.send("Tracing.end")
            while not done:
                page.wait_for_timeout(200)
    finally:
        handle.stop()
        source.close()
    threads = {(e["pid"], e["tid"]): e["args"]["name"] for e in events if e.get("name") == "thread_name"}
    print(f"renderer {args.renderer}: page warm-up {warm:.1f} s; {frames / args.seconds:.1f} animation frames/s"
          f" while traced ({args.seconds:g} s of a running payload-change run)")
    for title, prefixes in (("renderer main thread", ("CrRendererMain",)),
                            ("GPU process and compositor", ("CrGpuMain", "VizCompositorThread"))):
        print(f"\n{title} (% of wall time; nested events overlap their parents):")
        for name, share in _shares(events, threads, prefixes, args.seconds, 12):
            print(f"  {share:5.1f} %  {name}")


if __name__ == "__main__":
    main()

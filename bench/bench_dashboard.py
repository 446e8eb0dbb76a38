"""What a browser watching the dashboard gets, and what watching costs the loop.

Starts ``flexarm serve`` on loopback, then for 0, 1 and 5 headless Chromium
dashboards (Debian's chromium via Playwright) runs a realtime run and measures:

- websocket frames per second each browser receives, and its animation frames per second;
- telemetry latency loop -> browser: the status line shows the run time ``t`` of the
  latest sample (10 ms resolution); in realtime mode sample ``t`` was taken at wall time
  ``t0 + t``, with ``t0`` the least (response time - t) over /api/state polls; latency = wall time the browser's DOM
  showed ``t`` - (t0 + t) - 5 ms (half the display resolution);
- the loop's lateness (p50/p99/p99.9/max, missed periods) over the run, from /api/state.

The named alternative is the same run with no dashboard open (ratio column).

    python bench/bench_dashboard.py [--seconds 15]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: tests/ and web/

from tests.server.serverproc import ServerProcess, free_port
from web.browser import chromium

_OBSERVER = """
() => {
  window.__obs = []; window.__raf = 0;
  const tick = () => { window.__raf += 1; requestAnimationFrame(tick); }; requestAnimationFrame(tick);
  let last = null;
  new MutationObserver(() => {
    const m = document.body.innerText.match(/t = (\\d+\\.\\d\\d) s/);
    if (m && m[1] !== last) { last = m[1]; window.__obs.push([performance.timeOrigin + performance.now(), +m[1]]); }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
}
"""


COUNTS = (0, 1, 5)  # dashboards open


def _wait(cond: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(0.05)


def _measure(server: ServerProcess, dash: str, n: int, seconds: float, pw: Any) -> dict[str, Any]:
    def http(path: str, body: dict[str, Any] | None = None) -> Any:
        r = server.client.get(path) if body is None else server.client.post(path, json=body)
        r.raise_for_status()
        return r.json()

    pages = []
    frames = [0] * n
    for i in range(n):
        page = pw.new_context().new_page()

        def on_ws(ws: Any, i: int = i) -> None:
            ws.on("framereceived", lambda _f: frames.__setitem__(i, frames[i] + 1))

        page.on("websocket", on_ws)
        page.goto(dash)
        page.wait_for_function("() => /t = \\d/.test(document.body.innerText)", timeout=60_000)
        page.evaluate(_OBSERVER)
        pages.append(page)
    if http("/api/state")["phase"] != "idle":
        http("/api/run/reset", {})
    raf0 = [p.evaluate("window.__raf") for p in pages]  # before the clock starts: a starved page answers late
    http("/api/run/start", {"scenario": "payload-change", "mode": "realtime", "duration_s": seconds + 30})
    _wait(lambda: http("/api/state")["phase"] == "running", 10, "run did not start")
    offsets, f0, t_wall0 = [], list(frames), time.time()
    while time.time() - t_wall0 < seconds:
        s = http("/api/state")
        after = time.time()
        if s["phase"] == "running":
            offsets.append(after - s["t"])  # sample t was taken no later than `after`: t0 <= after - t
        time.sleep(0.1)
    state = http("/api/state")
    elapsed = time.time() - t_wall0
    t0 = min(offsets) if offsets else float("nan")
    lat: list[float] = []
    fps, raf = [], []
    for i, p in enumerate(pages):
        obs = p.evaluate("window.__obs || []")
        print(f"  browser {i}: {len(obs)} status-line updates seen", file=sys.stderr)
        lat += [w / 1000.0 - (t0 + t) - 0.005 for w, t in obs if t > 0.5]
        fps.append((frames[i] - f0[i]) / elapsed)
        raf.append((p.evaluate("window.__raf") - raf0[i]) / elapsed)
        p.context.close()
    if http("/api/state")["phase"] == "running":
        http("/api/run/stop", {})
    lat.sort()
    return {
        "n": n,
        "ws_fps": statistics.mean(fps) if fps else None,
        "raf_fps": statistics.mean(raf) if raf else None,
        "lat_p50_ms": 1e3 * lat[len(lat) // 2] if lat else None,
        "lat_p95_ms": 1e3 * lat[int(0.95 * (len(lat) - 1))] if lat else None,
        "timing": state["timing"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=15.0)
    args = ap.parse_args()
    dport = free_port()
    server = ServerProcess(Path(tempfile.mkdtemp(prefix="flexarm-bench-")), FLEXARM_DASHBOARD_PORT=str(dport))
    try:
        rows = []
        with chromium(width=1280, height=800) as pw:
            for n in COUNTS:
                rows.append(_measure(server, server.browser_url(dport), n, args.seconds, pw))
    finally:
        server.close()
    base = rows[0]["timing"]
    print(f"realtime payload-change run, Ts = 2 ms, {args.seconds:g} s per row, load avg {os.getloadavg()[0]:.2f}")
    print()
    print("| dashboards | ws frames/s per browser | animation frames/s | latency p50 [ms] | p95 [ms] "
          "| loop p50 [us] | p99 [us] | p99.9 [us] | max [us] | missed | p99 vs none |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        t = r["timing"]

        def f(v: Any, fmt: str = ".1f") -> str:
            return "-" if v is None else format(v, fmt)

        ratio = t["p99_us"] / base["p99_us"] if base["p99_us"] else float("nan")
        print(f"| {r['n']} | {f(r['ws_fps'])} | {f(r['raf_fps'])} | {f(r['lat_p50_ms'])} | {f(r['lat_p95_ms'])} "
              f"| {t['p50_us']:.0f} | {t['p99_us']:.0f} | {t['p999_us']:.0f} | {t['max_us']:.0f} | {t['missed']} "
              f"| {ratio:.2f}x |")  # fmt: skip


if __name__ == "__main__":
    main()

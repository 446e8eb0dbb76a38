"""What a browser watching the dashboard gets, and what watching costs the loop.

Starts ``flexarm serve`` on loopback, then runs a realtime run with no viewer (the idle
floor), with 1 headless Chromium dashboard (Debian's chromium via Playwright), and with 1 and 30
viewers that are websocket clients of the dashboard (viser's protocol spoken from Python:
the dashboard URL's session cookie, then msgpack over the websocket; not 30 browsers), and
measures:

- bytes per second each viewer receives (websocket payloads) and frames per second; a
  browser's animation frames per second;
- telemetry latency loop -> browser: the status line shows the run time ``t`` of the
  latest sample (10 ms resolution); in realtime mode sample ``t`` was taken at wall time
  ``t0 + t``, with ``t0`` the least (response time - t) over /api/state polls; latency = wall time the browser's DOM
  showed ``t`` - (t0 + t) - 5 ms (half the display resolution); a websocket viewer's
  "DOM time" is when the message carrying the new status line arrived;
- the server process's CPU (the API and the dashboard; % of one core) and the loop
  process's, from /proc over the measured interval;
- the loop's lateness (p50/p99/p99.9/max, missed periods) over the run, from /api/state.

The named alternative is the same run with no viewer (ratio column).

Two things of the measuring browser itself are kept out of the figures:

- a fresh page renders its first seconds at 1-2 animation frames per second while Chromium's
  software WebGL (SwiftShader: no GPU here) compiles three.js's shaders (28 s with viser's
  default environment map, 5 s without), then at ~50 when idle; every message queues behind
  those frames, so the browser row waits until the page draws at least :data:`WARM_FPS` frames
  per second and reports that wait as "warm-up" (a browser drawing on a GPU should wait far
  less; not measured here);
- Playwright hands a page's websocket frames to Python only while Python is inside a
  Playwright call, so the measured interval is spent in ``page.wait_for_timeout`` (a
  ``time.sleep`` there would count the frames of the page load into the interval).

    python bench/bench_dashboard.py [--seconds 15] [--viewers 30]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import msgspec
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: tests/ and web/

from tests.server.serverproc import ServerProcess, free_port
from web.browser import chromium, wait_until_drawing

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


WARM_FPS = 20.0  # a page drawing this many frames per second keeps up with the 30 Hz dashboard

_STATUS_T = re.compile(rb"t = (\d+\.\d\d) s")


class WireViewer:
    """A dashboard viewer without a page: viser's websocket with the browser session's
    cookie; counts the bytes it receives and notes when each new status-line ``t`` arrived."""

    def __init__(self, dash_url: str) -> None:
        with httpx.Client(follow_redirects=False, timeout=30) as http:  # the printed URL starts the session
            http.get(dash_url)
            cookie = "; ".join(f"{k}={v}" for k, v in http.cookies.items())
        origin = dash_url.split("/?", 1)[0]
        self.ws: ClientConnection = connect(
            origin.replace("http://", "ws://") + "/", subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            additional_headers={"Cookie": cookie, "Origin": origin}, open_timeout=60, max_size=None)
        self.bytes = self.frames = 0
        self.obs: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()
        self.ws.send(msgspec.msgpack.encode({  # viser counts a client once it has sent its camera
            "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 1.0],
            "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 600, "image_width": 800,
            "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0]}))

    def _drain(self) -> None:
        unzstd = zstandard.ZstdDecompressor()
        last = None
        while not self._stop.is_set():
            try:
                raw = self.ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:
                return
            now = time.time()
            assert isinstance(raw, bytes)
            self.bytes += len(raw)
            self.frames += 1
            size, packed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
            found = _STATUS_T.findall(unzstd.decompress(raw[16:16 + packed], max_output_size=size))
            if found and found[-1] != last:
                last = found[-1]
                self.obs.append((now * 1000.0, float(last)))

    def close(self) -> None:
        self._stop.set()
        self.ws.close()
        self._thread.join(5)


def cpu_s(pid: int) -> float:
    """User + system CPU time of ``pid`` in s (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# (kind, count); one websocket viewer is the pipeline loop -> dashboard -> socket without a page
# to render it (the browser row adds the measuring browser's own drawing, see the docstring)
#: (kind, viewers); a browser's kind names its software WebGL (web.browser.RENDERER_ARGS)
ROWS = (("none", 0), ("browser:swiftshader", 1), ("browser:llvmpipe", 1), ("viewers", 1), ("viewers", 30))


def _wait(cond: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(0.05)


def _measure(server: ServerProcess, dash: str, kind: str, n: int, seconds: float, pw: Any) -> dict[str, Any]:
    def http(path: str, body: dict[str, Any] | None = None) -> Any:
        r = server.client.get(path) if body is None else server.client.post(path, json=body)
        r.raise_for_status()
        return r.json()

    pages: list[Any] = []
    warm_s: list[float] = []
    viewers: list[WireViewer] = []
    frames = [0] * n
    nbytes = [0] * n
    for i in range(n if kind.startswith("browser") else 0):
        page = pw.new_context(renderer=kind.split(":")[1]).new_page()

        def on_frame(payload: Any, i: int = i) -> None:
            frames[i] += 1
            nbytes[i] += len(payload)

        page.on("websocket", lambda ws, cb=on_frame: ws.on("framereceived", cb))
        page.goto(dash)
        page.wait_for_function("() => /t = \\d/.test(document.body.innerText)", timeout=240_000)
        page.evaluate(_OBSERVER)
        warm_s.append(wait_until_drawing(page, fps=WARM_FPS))
        pages.append(page)
    if kind == "viewers":
        viewers = [WireViewer(dash) for _ in range(n)]
        _wait(lambda: all(v.frames > 3 for v in viewers), 120, "the viewers to get the page")
    if http("/api/state")["phase"] != "idle":
        http("/api/run/reset", {})
    raf0 = [p.evaluate("window.__raf") for p in pages]  # before the clock starts: a starved page answers late
    # 40 moves instead of the scenario's 4 (over by 6 s): the arm moves all through the measured interval
    http("/api/run/start", {"scenario": "payload-change", "mode": "realtime", "duration_s": seconds + 30,
                            "params": {"trajectory": {"moves": 40}}})
    _wait(lambda: http("/api/state")["phase"] == "running", 10, "run did not start")

    def pause(seconds: float) -> None:  # a page's frames reach Python only inside a Playwright call
        if pages:
            pages[0].wait_for_timeout(1000 * seconds)
        else:
            time.sleep(seconds)

    pause(1.0)  # past the first plot pushes of a new run
    for v in viewers:
        v.obs.clear()
    f0, b0 = list(frames), list(nbytes)
    vf0, vb0 = [v.frames for v in viewers], [v.bytes for v in viewers]
    cpu0 = (cpu_s(server.pid), cpu_s(server.loop_pid))
    offsets, t_wall0 = [], time.time()
    while time.time() - t_wall0 < seconds:
        s = http("/api/state")
        after = time.time()
        if s["phase"] == "running":
            offsets.append(after - s["t"])  # sample t was taken no later than `after`: t0 <= after - t
        pause(0.1)
    state = http("/api/state")
    elapsed = time.time() - t_wall0
    cpu = ((cpu_s(server.pid) - cpu0[0]) / elapsed, (cpu_s(server.loop_pid) - cpu0[1]) / elapsed)
    t0 = min(offsets) if offsets else float("nan")
    lat: list[float] = []
    fps, raf, bps = [], [], []
    for i, p in enumerate(pages):
        obs = p.evaluate("window.__obs || []")
        print(f"  browser {i}: {len(obs)} status-line updates seen", file=sys.stderr)
        lat += [w / 1000.0 - (t0 + t) - 0.005 for w, t in obs if t > 0.5]
        fps.append((frames[i] - f0[i]) / elapsed)
        bps.append((nbytes[i] - b0[i]) / elapsed)
        raf.append((p.evaluate("window.__raf") - raf0[i]) / elapsed)
        p.context.close()
    for i, v in enumerate(viewers):
        lat += [w / 1000.0 - (t0 + t) - 0.005 for w, t in v.obs if t > 0.5]
        fps.append((v.frames - vf0[i]) / elapsed)
        bps.append((v.bytes - vb0[i]) / elapsed)
    if viewers:
        print(f"  {len(viewers)} viewers: {sum(len(v.obs) for v in viewers)} status-line updates seen", file=sys.stderr)
    for v in viewers:
        v.close()
    if http("/api/state")["phase"] == "running":
        http("/api/run/stop", {})
    lat.sort()
    return {
        "kind": kind, "n": n,
        "ws_fps": statistics.mean(fps) if fps else None,
        "kB_s": statistics.mean(bps) / 1e3 if bps else None,
        "kB_s_max": max(bps) / 1e3 if bps else None,
        "raf_fps": statistics.mean(raf) if raf else None,
        "warm_s": max(warm_s) if warm_s else None,
        "lat_p50_ms": 1e3 * lat[len(lat) // 2] if lat else None,
        "lat_p95_ms": 1e3 * lat[int(0.95 * (len(lat) - 1))] if lat else None,
        "server_cpu": 100 * cpu[0], "loop_cpu": 100 * cpu[1],
        "timing": state["timing"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--viewers", type=int, default=30, help="websocket viewers of the last row")
    args = ap.parse_args()
    dport = free_port()
    server = ServerProcess(Path(tempfile.mkdtemp(prefix="flexarm-bench-")), FLEXARM_DASHBOARD_PORT=str(dport))
    try:
        rows = []
        with chromium(width=1280, height=800) as pw:
            for kind, n in ROWS:
                n = args.viewers if kind == "viewers" and n > 1 else n
                rows.append(_measure(server, server.browser_url(dport), kind, n, args.seconds, pw))
                print(f"  {kind} x{n} done", file=sys.stderr)
    finally:
        server.close()
    base = rows[0]["timing"]
    print(f"realtime payload-change run, Ts = 2 ms, {args.seconds:g} s per row, load avg {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} cores")
    print()
    print("| viewers | kB/s per viewer (max) | ws frames/s | animation frames/s | page warm-up [s] "
          "| latency p50 [ms] | p95 [ms] "
          "| server CPU [%] | loop CPU [%] | loop p50 [us] | p99 [us] | p99.9 [us] | max [us] | missed "
          "| p99 vs none |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        t = r["timing"]

        def f(v: Any, fmt: str = ".1f") -> str:
            return "-" if v is None else format(v, fmt)

        ratio = t["p99_us"] / base["p99_us"] if base["p99_us"] else float("nan")
        if r["kind"] == "none":
            label = "none (idle floor)"
        elif r["kind"].startswith("browser"):
            label = f"1 browser ({r['kind'].split(':')[1]} WebGL)"
        else:
            label = f"{r['n']} {r['kind'].rstrip('s')}{'s' * (r['n'] > 1)}"
        print(f"| {label} | {f(r['kB_s'])} ({f(r['kB_s_max'])}) | {f(r['ws_fps'])} | {f(r['raf_fps'])} "
              f"| {f(r['warm_s'])} "
              f"| {f(r['lat_p50_ms'])} | {f(r['lat_p95_ms'])} | {r['server_cpu']:.0f} | {r['loop_cpu']:.0f} "
              f"| {t['p50_us']:.0f} | {t['p99_us']:.0f} | {t['p999_us']:.0f} | {t['max_us']:.0f} | {t['missed']} "
              f"| {ratio:.2f}x |")  # fmt: skip


if __name__ == "__main__":
    main()

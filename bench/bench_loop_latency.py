"""Loop lateness of the 2 ms control loop: ours (a SCHED_FIFO child process, sleep + spin)
against the same loop run as a thread inside the server process, and the CPU each costs.

For each loop it measures lateness against absolute deadlines (p50, p99, p99.9, max in µs),
missed periods and the loop's own CPU time over the window (utime + stime from /proc, as a
percentage of one core), idle and while a load generator (a separate process) sends 50 HTTP
requests/s to the API and keeps 5 WS /api/stream clients connected. The API server is a
real uvicorn on 127.0.0.1 in this process, so the thread alternatives share its
interpreter lock exactly as they would in production. The loop process runs with the
fixed 1 ms spin (the default) and, for comparison in the same run, with the adaptive spin
(sized from its measured sleep overshoot); the idle loop's CPU (no run) is the idle floor.

    python bench/bench_loop_latency.py --seconds 60

With ``--page`` it measures instead the loop of a real ``flexarm serve`` (its own process, dashboard
on) over two windows of the same bench run: a realtime run with no browser, then one with a headless
Chromium drawing the dashboard page; for each it prints the loop's lateness and missed periods (the
run's record), its scheduling class and CPU set as ``GET /api/state`` reports them, and the
browser's CPU (all its processes, % of one core):

    python bench/bench_loop_latency.py --page --page-seconds 20
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import re
import secrets
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx
import uvicorn

from flexarm_core import Config, RunSession, apply_overrides
from server.api.app import create_app
from server.rt import messages as m
from server.rt.engine import Engine
from server.rt.pacer import Pacer
from server.settings import Settings

REQUESTS_PER_S = 50
STREAM_CLIENTS = 5


# ---- load generator (own process) -------------------------------------------------------
async def _load(url: str, ws_url: str, stop: Any, ready: Any, counts: Any) -> None:
    import websockets

    async def requests(client: httpx.AsyncClient) -> None:
        paths = ("/api/state", "/api/params", "/api/runs", "/api/health", "/api/scenarios")
        pending: set[asyncio.Task[None]] = set()

        async def one(path: str) -> None:
            await client.get(path)
            counts[0] += 1

        k, t_next = 0, time.monotonic()
        while not stop.is_set():  # open loop: a slow answer does not lower the offered rate
            task = asyncio.create_task(one(paths[k % len(paths)]))
            pending.add(task)
            task.add_done_callback(pending.discard)
            k += 1
            t_next += 1.0 / REQUESTS_PER_S
            await asyncio.sleep(max(0.0, t_next - time.monotonic()))

    async def stream(ws: Any) -> None:
        while not stop.is_set():
            await ws.recv()
            counts[1] += 1

    async with httpx.AsyncClient(base_url=url, timeout=10) as client:
        sockets = [await websockets.connect(f"{ws_url}/api/stream") for _ in range(STREAM_CLIENTS)]
        await client.get("/api/health")
        ready.set()
        await asyncio.gather(requests(client), *(stream(ws) for ws in sockets))


def load_main(url: str, ws_url: str, stop: Any, ready: Any, counts: Any) -> None:
    asyncio.run(_load(url, ws_url, stop, ready, counts))


class Load:
    """The load generator in its own process; the window starts once its clients are connected."""

    def __init__(self, url: str, ws_url: str) -> None:
        ctx = mp.get_context("spawn")
        self.stop, self.ready = ctx.Event(), ctx.Event()
        self.counts = ctx.Array("q", 2, lock=False)
        self.proc = ctx.Process(target=load_main, args=(url, ws_url, self.stop, self.ready, self.counts))

    def __enter__(self) -> Load:
        self.proc.start()
        if not self.ready.wait(60):
            raise RuntimeError("load generator did not connect")
        self.t0 = time.monotonic()
        self.start_counts = (int(self.counts[0]), int(self.counts[1]))
        return self

    def __exit__(self, *exc: object) -> None:
        self.elapsed = time.monotonic() - self.t0
        self.requests = int(self.counts[0]) - self.start_counts[0]
        self.messages = int(self.counts[1]) - self.start_counts[1]
        self.stop.set()
        self.proc.join(10)
        if self.proc.is_alive():
            self.proc.kill()


# ---- CPU ---------------------------------------------------------------------------------------
def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` in s (fields 14 and 15 of /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class CpuWindow:
    """CPU of ``pid`` over a ``with`` block, as a percentage of one core."""

    def __init__(self, pid: int) -> None:
        self.pid = pid

    def __enter__(self) -> CpuWindow:
        self.cpu0, self.wall0 = cpu_seconds(self.pid), time.monotonic()
        return self

    def __exit__(self, *exc: object) -> None:
        self.percent = 100 * (cpu_seconds(self.pid) - self.cpu0) / (time.monotonic() - self.wall0)


def machine_load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} CPUs"


# ---- the loops under test -------------------------------------------------------------------
def thread_loop(seconds: float, sample_time: float, *, spin_s: float) -> dict[str, Any]:
    """The same RunSession, paced by the same Pacer, as a thread in the server process."""
    config = apply_overrides(Config(), {"run.duration": seconds + 10, "run.sample_time": sample_time})
    result: dict[str, Any] = {}

    def body() -> None:
        session = RunSession(config, seed=0)
        pacer = Pacer(sample_time, spin_s=spin_s, adaptive=False)
        end = time.monotonic() + seconds
        cpu0, wall0 = time.thread_time(), time.monotonic()
        while time.monotonic() < end:
            pacer.wait()
            session.step()
        result.update(pacer.run_stats.figures().as_dict())
        result["cpu_percent"] = 100 * (time.thread_time() - cpu0) / (time.monotonic() - wall0)

    worker = threading.Thread(target=body, name="thread-loop")
    worker.start()
    worker.join()
    return result


def _floor_main(seconds: float, sample_time: float, spin_s: float, out: Any, cpu: int | None = None) -> None:
    from server.rt.pacer import request_realtime

    request_realtime(priority=50, cpu=cpu)
    pacer = Pacer(sample_time, spin_s=spin_s, adaptive=False)
    end = time.monotonic() + seconds
    cpu0, wall0 = time.process_time(), time.monotonic()
    while time.monotonic() < end:
        pacer.wait()
    figures = pacer.run_stats.figures().as_dict()
    figures["cpu_percent"] = 100 * (time.process_time() - cpu0) / (time.monotonic() - wall0)
    out.put(figures)


def floor_loop(seconds: float, sample_time: float, *, spin_s: float, cpu: int | None = None) -> dict[str, Any]:
    """The machine's floor: the bare pacer (fixed spin), no control work, in a SCHED_FIFO process
    (pinned to ``cpu`` if given)."""
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    proc = ctx.Process(target=_floor_main, args=(seconds, sample_time, spin_s, out, cpu))
    proc.start()
    figures: dict[str, Any] = out.get(timeout=seconds + 60)
    proc.join(10)
    return figures


def child_loop(client: httpx.Client, seconds: float) -> dict[str, Any]:
    """Ours: a realtime run in the server's loop process (default spin), timed by the loop itself."""
    pid = client.get("/api/health").json()["loop_pid"]
    run_id = client.post("/api/run/start", json={"duration_s": seconds + 30}).json()["run_id"]
    with CpuWindow(pid) as cpu:
        time.sleep(seconds)  # measuring for a fixed window, not waiting for a condition
    client.post("/api/run/stop")
    timing: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()["timing"]
    client.post("/api/run/reset")
    return {**timing, "cpu_percent": cpu.percent}


def engine_loop(seconds: float, sample_time: float, *, spin_s: float, adaptive: bool) -> dict[str, Any]:
    """The same loop process, spawned on its own with the spin chosen here (fixed or adaptive)."""
    ended: list[m.RunEnded] = []
    engine = Engine(m.LoopSpec(sample_time_s=sample_time, spin_s=spin_s, adaptive_spin=adaptive),
                    on_rows=lambda serial, rows: None, on_run_ended=ended.append)
    engine.start()
    try:
        config = apply_overrides(Config(), {"run.duration": seconds + 30, "run.sample_time": sample_time})
        engine.request(lambda req: m.Start(req, 1, config, "realtime", 0, m.BackendSpec()), timeout_s=10)
        assert engine.pid is not None
        with CpuWindow(engine.pid) as cpu:
            time.sleep(seconds)  # a measurement window
        engine.request(lambda req: m.Stop(req))
        deadline = time.monotonic() + 30
        while not ended and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        engine.stop()
    timing = ended[0].timing
    assert timing is not None
    return {**timing, "cpu_percent": cpu.percent}


def idle_cpu(client: httpx.Client, seconds: float) -> float:
    """CPU of the server's loop process with no run (the idle floor), % of a core."""
    pid = client.get("/api/health").json()["loop_pid"]
    with CpuWindow(pid) as cpu:
        time.sleep(seconds)  # a measurement window
    return cpu.percent


# ---- the loop with a browser drawing the page ------------------------------------------------
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
PLOTS_READY_JS = ("() => !!(window.__viserTestpoints && window.__viserTestpoints.uplots"
                  " && Object.keys(window.__viserTestpoints.uplots).length >= 3)")
PAGE_LOAD_S = 120  # the page loads in software WebGL on a shared 2-core machine: ~10 s, often more


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


class ServeProcess:
    """``python -m server.cli serve`` (API + dashboard) on 127.0.0.1 free ports, in its own session."""

    def __init__(self, data_dir: Path, sample_time: float) -> None:
        self.port, token = _free_port(), secrets.token_urlsafe(24)
        env = {**os.environ, "FLEXARM_DASHBOARD_PORT": str(_free_port()), "FLEXARM_BROWSER_TOKEN": token,
               "FLEXARM_SAMPLE_TIME_S": repr(sample_time)}
        env.pop("FLEXARM_OPERATOR_TOKEN", None)
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "server.cli", "serve", "--port", str(self.port), "--data-dir", str(data_dir)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self.lines: list[str] = []
        self.dashboard_url: str | None = None
        self._found = threading.Event()
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=30)
        threading.Thread(target=self._read, daemon=True).start()
        if not self._found.wait(120) or self.dashboard_url is None:
            self.close()
            raise RuntimeError("flexarm serve did not print its dashboard URL:\n" + "\n".join(self.lines[-20:]))
        deadline = time.monotonic() + 60
        while not self._healthy():
            if time.monotonic() > deadline:
                raise RuntimeError("flexarm serve's loop did not come up")
            time.sleep(0.1)  # polling the server's start-up

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            match = re.search(r"flexarm: dashboard\s+(http://127\.0\.0\.1:\d+/\?token=\S+)", line)
            if match:
                self.dashboard_url = match.group(1)
                self._found.set()
        self._found.set()  # the server ended: stop waiting

    def _healthy(self) -> bool:
        try:
            return bool(self.client.get("/api/health").json()["loop_alive"])
        except httpx.TransportError:
            return False

    def close(self) -> None:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def _descendants(root: int) -> set[int]:
    """The pids below ``root`` (from /proc/*/stat's parent field)."""
    parent: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    below: set[int] = set()
    frontier = {root}
    while frontier:
        frontier = {pid for pid, ppid in parent.items() if ppid in frontier} - below
        below |= frontier
    return below


def _browser_cpu() -> dict[int, float]:
    """CPU seconds of each Chromium process below this one (Playwright's driver excluded)."""
    seconds = {}
    for pid in _descendants(os.getpid()):
        try:
            if "chromium" in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace"):
                seconds[pid] = cpu_seconds(pid)
        except OSError:
            continue
    return seconds


def steal_ticks(cpu: int) -> int:
    """Clock ticks the hypervisor took from ``cpu`` (the steal field of /proc/stat's cpuN line)."""
    for line in Path("/proc/stat").read_text().splitlines():
        if line.startswith(f"cpu{cpu} "):
            return int(line.split()[8])
    return 0


def preemptions(pid: int) -> int:
    """Times ``pid``'s threads were taken off the CPU against their will (nonvoluntary_ctxt_switches)."""
    total = 0
    for status in Path(f"/proc/{pid}/task").glob("*/status"):
        for line in status.read_text().splitlines():
            if line.startswith("nonvoluntary_ctxt_switches:"):
                total += int(line.split()[1])
    return total


def _page_window(serve: ServeProcess, seconds: float, page: Any) -> dict[str, Any]:
    """A realtime run of ``seconds`` s in the served loop; ``page`` (or None) draws the dashboard meanwhile."""
    client = serve.client
    frames0 = page.evaluate("() => window.__benchFrames") if page is not None else 0
    run_id = client.post("/api/run/start", json={"duration_s": seconds + 30}).json()["run_id"]
    placement = client.get("/api/state").json()["placement"]["loop"]
    loop_pid = placement["pid"]
    loop_cpu = placement["cpus"][0] if len(placement["cpus"]) == 1 else None
    steal0 = steal_ticks(loop_cpu) if loop_cpu is not None else 0
    preempt0 = preemptions(loop_pid)
    browser0, wall0 = _browser_cpu(), time.monotonic()
    with CpuWindow(loop_pid) as cpu:
        time.sleep(seconds)  # measuring for a fixed window, not waiting for a condition
    browser1, wall = _browser_cpu(), time.monotonic() - wall0
    steal = (steal_ticks(loop_cpu) - steal0) / os.sysconf("SC_CLK_TCK") if loop_cpu is not None else None
    preempted = preemptions(loop_pid) - preempt0
    client.post("/api/run/stop")
    frames = (page.evaluate("() => window.__benchFrames") - frames0) if page is not None else 0
    time.sleep(1.0)  # the run's record closes after its stop
    timing: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()["timing"]
    client.post("/api/run/reset")
    browser = sum(browser1[pid] - browser0.get(pid, 0.0) for pid in browser1)
    return {**timing, "cpu_percent": cpu.percent, "policy": placement["policy"], "cpus": placement["cpus"],
            "browser_percent": 100 * browser / wall if page is not None else None,
            "fps": frames / wall if page is not None else None, "loop_cpu": loop_cpu,
            "steal_percent": None if steal is None else 100 * steal / wall, "preempted": preempted}


def _conditions(serve: ServeProcess, seconds: float, sample_time: float, page: Any,
                name: str, rows: list[tuple[str, dict[str, Any]]]) -> None:
    """The served loop's window, then the floor's (the bare pacer, pinned where the loop is) under ``page``."""
    served = _page_window(serve, seconds, page)
    rows.append((f"{name}: served loop", served))
    print(f"  done: {name}, served loop", file=sys.stderr, flush=True)
    floor = floor_loop(seconds, sample_time, spin_s=1e-3, cpu=served["loop_cpu"])
    rows.append((f"{name}: floor", {**floor, "policy": "SCHED_FIFO priority 50 (bare pacer)",
                                    "cpus": [served["loop_cpu"]], "browser_percent": None, "fps": None,
                                    "steal_percent": None, "preempted": None}))
    print(f"  done: {name}, floor", file=sys.stderr, flush=True)


def page_bench(seconds: float, sample_time: float) -> int:
    """The served loop's lateness without and with a Chromium drawing the dashboard, same run."""
    from playwright.sync_api import sync_playwright

    load_before = machine_load()
    serve = ServeProcess(Path(tempfile.mkdtemp(prefix="flexarm-bench-page-")), sample_time)
    rows: list[tuple[str, dict[str, Any]]] = []
    try:
        assert serve.dashboard_url is not None
        _page_window(serve, min(seconds, 3.0), None)  # a warm-up run: the first run's one-off costs are not the page's
        _conditions(serve, seconds, sample_time, None, "no browser", rows)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=CHROMIUM_ARGS)
            try:
                page = browser.new_context(viewport={"width": 1600, "height": 900}).new_page()
                page.goto(serve.dashboard_url)
                page.wait_for_function(PLOTS_READY_JS, timeout=PAGE_LOAD_S * 1000)
                # frames the page draws: counted by requestAnimationFrame in the page itself
                page.evaluate("() => { window.__benchFrames = 0; const tick = () => { window.__benchFrames++;"
                              " requestAnimationFrame(tick); }; requestAnimationFrame(tick); }")
                _conditions(serve, seconds, sample_time, page, "page open", rows)
            finally:
                browser.close()
    finally:
        serve.close()
    load_after = machine_load()

    print(f"\nloop of flexarm serve (its own process), {seconds:g} s realtime run per window at "
          f"Ts = {sample_time * 1e3:g} ms")
    print(f"machine: {load_before} before, {load_after} after (shared machines inflate the tails)\n")
    header = (f"{'window':28} {'periods':>8} {'missed':>6} {'p50 µs':>7} {'p99 µs':>7} {'max µs':>8} "
              f"{'CPU %':>6} {'steal %':>7} {'preempt':>7} {'browser %':>9} {'fps':>5}  scheduling, CPU set")
    print(header)
    print("-" * len(header))

    def cell(value: float | None, fmt: str) -> str:
        return "-" if value is None else format(value, fmt)

    for name, fig in rows:
        print(f"{name:28} {fig['periods']:8d} {fig['missed']:6d} {fig['p50_us']:7.0f} {fig['p99_us']:7.0f} "
              f"{fig['max_us']:8.0f} {fig['cpu_percent']:6.1f} {cell(fig['steal_percent'], '.1f'):>7} "
              f"{cell(fig['preempted'], 'd'):>7} {cell(fig['browser_percent'], '.0f'):>9} "
              f"{cell(fig['fps'], '.1f'):>5}  {fig['policy']}, cpus {fig['cpus']}")
    print("\nserved loop = a realtime run in flexarm serve's loop process; its scheduling and CPU set are what"
          "\nGET /api/state reports (read from the kernel). floor = the bare pacer (no control work) in a"
          "\nSCHED_FIFO process pinned to the same CPU, right after: what this machine gives any such process."
          "\nCPU % = the loop's own CPU over the window, % of one core; steal % = time the hypervisor took from"
          "\nthe loop's CPU; preempt = the loop's involuntary context switches; browser % = CPU of all Chromium"
          "\nprocesses, % of one core; fps = requestAnimationFrame callbacks in the page per s.")
    by_name = dict(rows)
    for name in ("no browser", "page open"):
        served, floor = by_name[f"{name}: served loop"], by_name[f"{name}: floor"]
        print(f"{name}: served loop missed {served['missed']} periods, the floor {floor['missed']}")
    extra = by_name["page open: served loop"]["missed"] - by_name["no browser: served loop"]["missed"]
    print(f"missed periods with the page beyond those without: {max(extra, 0)}")
    return 0


# ---- main -----------------------------------------------------------------------------------
def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="measurement per case (default 60)")
    parser.add_argument("--sample-time", type=float, default=2e-3, help="period in s (default 0.002)")
    parser.add_argument("--page", action="store_true",
                        help="measure a served loop without and with a Chromium drawing the dashboard instead")
    parser.add_argument("--page-seconds", type=float, default=20.0, help="window per --page case (default 20)")
    args = parser.parse_args()
    if args.page:
        return page_bench(args.page_seconds, args.sample_time)

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    settings = Settings(data_dir=Path(tempfile.mkdtemp(prefix="flexarm-bench-")), dashboard_port=0,
                        port=port, sample_time_s=args.sample_time)
    server = uvicorn.Server(uvicorn.Config(create_app(settings), log_level="warning"))
    threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    url, ws_url = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"
    client = httpx.Client(base_url=url, timeout=30)
    scheduler = client.get("/api/health").json()["scheduler"]

    cases = {
        "ours: child process, fixed 1 ms spin": lambda: child_loop(client, args.seconds),
        "loop process, adaptive spin": lambda: engine_loop(args.seconds, args.sample_time,
                                                           spin_s=settings.spin_s, adaptive=True),
        "thread in server, plain sleep": lambda: thread_loop(args.seconds, args.sample_time, spin_s=0.0),
        "thread in server, sleep+spin": lambda: thread_loop(args.seconds, args.sample_time,
                                                            spin_s=settings.spin_s),
        "floor: bare pacer, FIFO process": lambda: floor_loop(args.seconds, args.sample_time,
                                                              spin_s=settings.spin_s),
    }
    load_before = machine_load()
    idle_floor = {"idle": idle_cpu(client, min(args.seconds, 10.0))}
    rows = []
    for load in (False, True):
        for name, measure in cases.items():
            if load:
                with Load(url, ws_url) as gen:
                    figures = measure()
                rate = f"{gen.requests / gen.elapsed:.0f} req/s, {gen.messages / gen.elapsed:.0f} msg/s"
            else:
                figures, rate = measure(), "-"
            rows.append((name, "loaded" if load else "idle", figures, rate))
            print(f"  done: {name} ({rows[-1][1]})", file=sys.stderr, flush=True)
        if load:
            with Load(url, ws_url):
                idle_floor["loaded"] = idle_cpu(client, min(args.seconds, 10.0))
    load_after = machine_load()
    client.close()
    server.should_exit = True

    ours = {cond: fig for name, cond, fig, _ in rows if name.startswith("ours")}
    print(f"\nloop lateness, {args.seconds:g} s per case at Ts = {args.sample_time * 1e3:g} ms; "
          f"loop process: {scheduler}; load: {REQUESTS_PER_S} req/s + {STREAM_CLIENTS} stream clients\n")
    print(f"machine: {load_before} before, {load_after} after (shared machines inflate the tails)\n")
    header = (f"{'loop':36} {'cond':7} {'periods':>8} {'missed':>6} {'p50 µs':>8} {'p99 µs':>8} "
              f"{'p99.9 µs':>9} {'max µs':>9} {'p99 ratio':>9} {'CPU %':>6}  achieved load")
    print(header)
    print("-" * len(header))
    for name, cond, fig, rate in rows:
        ratio = fig["p99_us"] / max(ours[cond]["p99_us"], 1.0)
        print(f"{name:36} {cond:7} {fig['periods']:8d} {fig['missed']:6d} {fig['p50_us']:8.0f} "
              f"{fig['p99_us']:8.0f} {fig['p999_us']:9.0f} {fig['max_us']:9.0f} {ratio:8.1f}x "
              f"{fig['cpu_percent']:6.1f}  {rate}")
    for cond, percent in idle_floor.items():
        print(f"{'idle floor: loop process, no run':36} {cond:7} {'':>8} {'':>6} {'':>8} {'':>8} {'':>9} "
              f"{'':>9} {'':>9} {percent:6.1f}")
    print("\nCPU % = the loop's own CPU time over the window / the window, in % of one core.")
    print("p99 ratio = p99 of that loop / p99 of ours under the same condition "
          "(histogram resolution 1 µs; ours is floored at 1 µs for the ratio).\n"
          "floor = what this machine gives any SCHED_FIFO process with no work at all: lateness\n"
          "at or near it is the kernel's and the hypervisor's, not the loop's.")
    target = all(f["p99_us"] < 100 and f["missed"] == 0 for f in ours.values())
    print(f"target (ours: p99 < 100 µs, no missed periods): {'met' if target else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

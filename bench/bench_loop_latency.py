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
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx
import uvicorn
from loop_measure import CpuWindow, floor_loop, machine_load
from loop_page import page_bench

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

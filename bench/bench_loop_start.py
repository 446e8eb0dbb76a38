"""What a loop process's start costs: multiprocessing's "spawn" against "forkserver", in one run.

Each method starts and stops an :class:`~server.rt.engine.Engine` ``--starts`` times (its first start
under forkserver also starts the fork server: shown apart), runs one realtime run of ``--periods``
periods on each method's first loop process and prints the lateness of its first periods (warm-up
must leave no first-call cost to them), then times a whole server start (the app's lifespan through
TestClient, as tests/server/conftest.py's LiveServer starts it) and its teardown, with each method.

    python bench/bench_loop_start.py --starts 3
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from fastapi.testclient import TestClient

from flexarm_core.params import Config
from flexarm_core.plan import prepare_run
from server.api.app import create_app
from server.rt import engine as rt_engine
from server.rt import messages as m
from server.rt.parentage import START_METHODS, loop_context
from server.rt.shared import RING_INDEX
from server.rt.warmup import warm_up_plans
from server.settings import Settings


def first_run_lateness(engine: rt_engine.Engine, periods: int) -> np.ndarray:
    """Lateness [µs] of the first ``periods`` periods of a realtime run on the engine's fresh loop."""
    ended: list[m.RunEnded] = []
    engine.on_run_ended = ended.append
    config = Config()
    duration = periods * config.run.sample_time
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, duration=duration))
    engine.request(lambda req: m.Start(req, 1, config, "realtime", 0, m.BackendSpec(), prepare_run(config)),
                   timeout_s=30)
    deadline = time.monotonic() + duration + 30
    while not ended and time.monotonic() < deadline:
        time.sleep(0.05)
    ring = engine.blocks.ring
    rows = ring[ring[:, RING_INDEX["serial"]] == 1]
    return rows[:periods, RING_INDEX["lateness_us"]]


def loop_starts(method: str, starts: int, periods: int) -> dict[str, Any]:
    spec = m.LoopSpec(start_method=method, warm_up_plans=warm_up_plans())  # as the server gives them
    engine = rt_engine.Engine(spec, on_rows=lambda serial, rows: None, on_run_ended=lambda ended: None)
    start_s, stop_s, late = [], [], np.zeros(0)
    for k in range(starts):
        t0 = time.perf_counter()
        engine.start()
        t1 = time.perf_counter()
        if k == 0:
            late = first_run_lateness(engine, periods)
        t2 = time.perf_counter()
        engine.stop()
        start_s.append(t1 - t0)
        stop_s.append(time.perf_counter() - t2)
    return {"first": start_s[0], "later": statistics.median(start_s[1:] or start_s),
            "stop": statistics.median(stop_s), "late": late, "scheduler": engine.scheduler}


def server_start(method: str) -> tuple[float, float]:
    """A whole server's start (create_app and its lifespan) and teardown [s] with ``method``."""
    original = rt_engine.loop_context
    rt_engine.loop_context = lambda _: loop_context(method)  # the server's LoopSpec has the default
    try:
        with tempfile.TemporaryDirectory() as data_dir:
            t0 = time.perf_counter()
            client = TestClient(create_app(Settings(data_dir=Path(data_dir), dashboard_port=0)))
            client.__enter__()
            t1 = time.perf_counter()
            client.__exit__(None, None, None)
            return t1 - t0, time.perf_counter() - t1
    finally:
        rt_engine.loop_context = original


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=3, help="loop starts per method (1-20)")
    parser.add_argument("--periods", type=int, default=200, help="first periods whose lateness is shown (10-5000)")
    args = parser.parse_args()
    if not 1 <= args.starts <= 20 or not 10 <= args.periods <= 5000:
        parser.error(f"--starts must be in 1-20 and --periods in 10-5000, not {args.starts} and {args.periods}")
    methods = ("spawn", "forkserver")
    assert set(methods) == set(START_METHODS)
    loops = {method: loop_starts(method, args.starts, args.periods) for method in methods}
    servers = {method: server_start(method) for method in methods}
    print(f"machine load {Path('/proc/loadavg').read_text().split()[0]}, {mp.cpu_count()} CPUs")
    print(f"{'method':<11} {'1st start s':>11} {'later s':>8} {'stop s':>7} {'server s':>9} {'teardown s':>10} "
          f"{'late p50 µs':>11} {'late max µs':>11} {'max 1st 10':>10}  scheduler")
    for method in methods:
        r, (up, down) = loops[method], servers[method]
        late = r["late"]
        print(f"{method:<11} {r['first']:>11.2f} {r['later']:>8.2f} {r['stop']:>7.2f} {up:>9.2f} {down:>10.2f} "
              f"{np.median(late):>11.0f} {late.max():>11.0f} {late[:10].max():>10.0f}  {r['scheduler']}")
    spawn, fork = loops["spawn"], loops["forkserver"]
    print(f"ratio spawn/forkserver: loop start (later) {spawn['later'] / fork['later']:.1f}x, "
          f"server start {servers['spawn'][0] / servers['forkserver'][0]:.1f}x")


if __name__ == "__main__":
    main()

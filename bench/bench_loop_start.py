"""What a loop process's start costs: multiprocessing's "spawn" against "forkserver", in one run.

Each method starts and stops an :class:`~server.rt.engine.Engine` ``--starts`` times (its first start
under forkserver also starts the fork server: shown apart), runs two realtime runs of ``--periods``
periods on each method's first loop process and prints the longest period's work and the missed
periods of each (warm-up must leave the first run no first-call cost the second does not pay),
then times a whole server start (the app's lifespan through TestClient, as tests/server/conftest.py's
LiveServer starts it) and its teardown, with each method (the fork server already running, as in a
test worker after its first server; a fresh server process pays the "1st start" once).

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

from flexarm_core.config.params import Config
from flexarm_core.control.plan import prepare_run
from server.rt import engine as rt_engine
from server.rt import messages as m
from server.rt.parentage import START_METHODS, loop_context
from server.rt.warmup import warm_up_plans


def run_timing(engine: rt_engine.Engine, serial: int, periods: int) -> dict[str, Any]:
    """A realtime run of ``periods`` periods on the engine's loop: its timing figures (server.rt.timing)."""
    ended: list[m.RunEnded] = []
    engine.on_run_ended = ended.append
    config = Config()
    duration = periods * config.run.sample_time
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, duration=duration))
    engine.request(lambda req: m.Start(req, serial, config, "realtime", 0, m.BackendSpec(), prepare_run(config)),
                   timeout_s=30)
    deadline = time.monotonic() + duration + 30
    while not ended and time.monotonic() < deadline:
        time.sleep(0.05)
    if not ended or ended[0].timing is None:
        raise SystemExit(f"run {serial} did not end with its timing within {duration + 30:g} s")
    return ended[0].timing


def loop_starts(method: str, starts: int, periods: int) -> dict[str, Any]:
    spec = m.LoopSpec(start_method=method, warm_up_plans=warm_up_plans())  # as the server gives them
    engine = rt_engine.Engine(spec, on_rows=lambda serial, rows: None, on_run_ended=lambda ended: None)
    start_s, stop_s, runs = [], [], ({}, {})
    for k in range(starts):
        t0 = time.perf_counter()
        engine.start()
        t1 = time.perf_counter()
        if k == 0:  # the first run of a fresh loop process against its second: a first-call cost shows
            runs = (run_timing(engine, 1, periods), run_timing(engine, 2, periods))
        t2 = time.perf_counter()
        engine.stop()
        start_s.append(t1 - t0)
        stop_s.append(time.perf_counter() - t2)
    return {"first": start_s[0], "later": statistics.median(start_s[1:] or start_s),
            "stop": statistics.median(stop_s), "runs": runs, "scheduler": engine.scheduler}


def server_start(method: str) -> tuple[float, float]:
    """A whole server's start (create_app and its lifespan) and teardown [s] with ``method``."""
    # imported here: a loop process imports this module as its main (both methods), and the app's
    # imports are not the loop's; the CLI's main module (server.cli) is as light
    from fastapi.testclient import TestClient

    from server.api.app import create_app
    from server.settings import Settings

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
    parser.add_argument("--periods", type=int, default=200, help="periods of each timed run (10-5000)")
    args = parser.parse_args()
    if not 1 <= args.starts <= 20 or not 10 <= args.periods <= 5000:
        parser.error(f"--starts must be in 1-20 and --periods in 10-5000, not {args.starts} and {args.periods}")
    methods = ("spawn", "forkserver")
    assert set(methods) == set(START_METHODS)
    loops = {method: loop_starts(method, args.starts, args.periods) for method in methods}
    servers = {method: server_start(method) for method in methods}
    print(f"machine load {Path('/proc/loadavg').read_text().split()[0]}, {mp.cpu_count()} CPUs")
    print(f"{'method':<11} {'1st start s':>11} {'later s':>8} {'stop s':>7} {'server s':>9} {'teardown s':>10} "
          f"{'work max 1st/2nd run µs':>24} {'missed 1st/2nd':>14}  scheduler")
    for method in methods:
        r, (up, down) = loops[method], servers[method]
        first, second = r["runs"]
        work = f"{first['work_max_us']:.0f} / {second['work_max_us']:.0f}"
        missed = f"{first['missed']} / {second['missed']}"
        print(f"{method:<11} {r['first']:>11.2f} {r['later']:>8.2f} {r['stop']:>7.2f} {up:>9.2f} {down:>10.2f} "
              f"{work:>24} {missed:>14}  {r['scheduler']}")
    spawn, fork = loops["spawn"], loops["forkserver"]
    print(f"ratio spawn/forkserver: loop start (later) {spawn['later'] / fork['later']:.1f}x, "
          f"server start {servers['spawn'][0] / servers['forkserver'][0]:.1f}x")


if __name__ == "__main__":
    main()

"""The loop under the server's heaviest work: three CSV downloads of a long record and a job.

A real ``flexarm serve`` (child process, 127.0.0.1) records a realtime run twice: once idle
(the floor, in the same run) and once while three clients download a long record's
data.csv over and over and an experiments job computes. For each window it prints the
loop's lateness (p50/p99/max µs, missed periods, from the run record's timing, as
bench/bench_loop_latency.py reads them), the /api/state response time seen by a poller,
and the server's peak RSS. The bare SCHED_FIFO pacer (bench_loop_latency.floor_loop) is
the machine's own floor.

    python bench/bench_server_load.py --seconds 30 --rows 600000
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import httpx
import numpy as np
from bench_loop_latency import floor_loop

from flexarm_core import COLUMNS
from server.records.store import RunStore, new_run_id
from tests.server.serverproc import ServerProcess, rss_kib

DOWNLOADERS = 3


def write_record(data_dir: Path, rows: int) -> str:
    """A finished record of ``rows`` samples at Ts = 0.5 ms (the issue's 300 s: 600k rows)."""
    store = RunStore(data_dir)
    run_id = new_run_id()
    writer = store.create(run_id, params={}, metadata={"kind": "live", "status": "finished",
                                                       "columns": list(COLUMNS), "sample_time": 5e-4})
    for start in range(0, rows, 200_000):
        t = np.arange(start, min(rows, start + 200_000)) * 5e-4
        block = np.empty((t.size, len(COLUMNS)))
        block[:, 0] = t
        block[:, 1:] = np.sin(t)[:, None] * np.linspace(0.1, 2.0, len(COLUMNS) - 1)
        writer.append(block)
    writer.close()
    return run_id


class Window:
    """While open: poll /api/state every 50 ms (latency) and the server's RSS (peak)."""

    def __init__(self, server: ServerProcess) -> None:
        self.server, self.stop = server, threading.Event()
        self.latency_ms: list[float] = []
        self.peak_kib = 0
        self.thread = threading.Thread(target=self._poll, daemon=True)

    def _poll(self) -> None:
        with httpx.Client(base_url=self.server.url, timeout=60) as client:
            while not self.stop.wait(0.05):
                t0 = time.perf_counter()
                client.get("/api/state")
                self.latency_ms.append((time.perf_counter() - t0) * 1e3)
                self.peak_kib = max(self.peak_kib, rss_kib(self.server.pid))

    def __enter__(self) -> Window:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()


def realtime_run(client: httpx.Client, seconds: float) -> dict[str, Any]:
    run_id = client.post("/api/run/start", json={"duration_s": seconds + 60}).json()["run_id"]
    time.sleep(seconds)  # measuring for a fixed window, not waiting for a condition
    client.post("/api/run/stop")
    deadline = time.monotonic() + 30
    while (record := client.get(f"/api/runs/{run_id}").json())["status"] == "running":
        if time.monotonic() > deadline:
            raise RuntimeError("the run did not stop")
        time.sleep(0.05)
    client.post("/api/run/reset")
    timing: dict[str, Any] = record["timing"]
    return timing


def downloader(url: str, run_id: str, stop: threading.Event, counted: list[int]) -> None:
    with httpx.Client(base_url=url, timeout=600) as client:
        while not stop.is_set():
            with client.stream("GET", f"/api/runs/{run_id}/data.csv") as response:
                for piece in response.iter_raw():
                    counted[0] += len(piece)
                    if stop.is_set():
                        break


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="measurement per window (default 30)")
    parser.add_argument("--rows", type=int, default=600_000, help="rows of the downloaded record (default 600k)")
    args = parser.parse_args()

    data_dir = Path(tempfile.mkdtemp(prefix="flexarm-bench-load-"))
    record = write_record(data_dir, args.rows)
    server = ServerProcess(data_dir)
    rows = []
    try:
        client = server.client
        with Window(server) as idle:
            rows.append(("idle (same server, no load)", realtime_run(client, args.seconds), idle, 0))
        stop, counted = threading.Event(), [0]
        threads = [threading.Thread(target=downloader, args=(server.url, record, stop, counted), daemon=True)
                   for _ in range(DOWNLOADERS)]
        job = client.post("/api/experiments", json=[{"duration_s": 600.0}] * 4)
        assert job.status_code == 202, job.text
        for thread in threads:
            thread.start()
        with Window(server) as loaded:
            timing = realtime_run(client, args.seconds)
        stop.set()
        job_state = client.get(job.headers["location"]).json()
        client.delete(job.headers["location"])
        for thread in threads:
            thread.join(60)
        rows.append((f"{DOWNLOADERS} downloads + a job", timing, loaded, counted[0]))
    finally:
        server.close()
    floor = floor_loop(args.seconds, 2e-3, spin_s=1e-3)

    print(f"\nloop lateness at Ts = 2 ms, {args.seconds:g} s per window; record of {args.rows:,} rows "
          f"({args.rows * 5e-4:g} s at 0.5 ms)")
    print(f"{'window':30} {'periods':>8} {'missed':>6} {'p50 µs':>7} {'p99 µs':>7} {'max µs':>8} "
          f"{'state p50 ms':>12} {'state max ms':>12} {'RSS MB':>7} {'CSV MB/s':>8}")
    for name, fig, window, nbytes in rows:
        lat = window.latency_ms or [float("nan")]
        print(f"{name:30} {fig['periods']:8d} {fig['missed']:6d} {fig['p50_us']:7.0f} {fig['p99_us']:7.0f} "
              f"{fig['max_us']:8.0f} {statistics.median(lat):12.1f} {max(lat):12.1f} "
              f"{window.peak_kib / 1024:7.0f} {nbytes / 1e6 / args.seconds:8.1f}")
    print(f"{'floor: bare pacer, FIFO':30} {floor['periods']:8d} {floor['missed']:6d} {floor['p50_us']:7.0f} "
          f"{floor['p99_us']:7.0f} {floor['max_us']:8.0f}")
    idle_fig, loaded_fig = rows[0][1], rows[1][1]
    with contextlib.suppress(ZeroDivisionError):
        print(f"\nloaded / idle p99: {loaded_fig['p99_us'] / max(idle_fig['p99_us'], 1):.2f}; "
              f"the job was {job_state['state']} with {job_state['progress']} at the end of the window")
    return 0


if __name__ == "__main__":
    sys.exit(main())

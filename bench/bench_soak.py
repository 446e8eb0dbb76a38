"""Soak: a realtime run under 20 stream clients and 100 requests/s, against the same run unloaded.

Runs `flexarm serve` (simulated arm) as a child process on 127.0.0.1, then for each case
starts a realtime run and measures it for ``--seconds``: the loop's lateness (p50/p99/p99.9/
max µs, missed periods, from the run record), the load's outcome (requests tried, 2xx,
rejected 4xx, 5xx, transport errors, stream messages) and the RSS of the server and loop
processes at the start and end of the window. Ratios compare loaded against idle.

    python bench/bench_soak.py --seconds 60
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.server.serverproc import ServerProcess, rss_kib
from tests.server.soakload import LoadFigures, run_load

WARMUP_S = 3.0


def measure(server: ServerProcess, seconds: float, *, load: bool, clients: int, rate: float) -> dict[str, Any]:
    run_id = server.client.post("/api/run/start", json={"duration_s": seconds + 600}).json()["run_id"]
    pids = {"server": server.pid, "loop": server.loop_pid}
    if load:
        fig = run_load(server.url, server.ws_url, seconds=seconds, warmup_s=WARMUP_S,
                       stream_clients=clients, rate_hz=rate, pids=pids)
    else:
        fig = LoadFigures()
        time.sleep(WARMUP_S)  # a fixed measurement window, not a wait for a condition
        fig.rss_start_kib = {name: rss_kib(pid) for name, pid in pids.items()}
        time.sleep(seconds)
        fig.rss_end_kib = {name: rss_kib(pid) for name, pid in pids.items()}
        fig.seconds = WARMUP_S + seconds
    server.client.post("/api/run/stop")
    deadline = time.monotonic() + 30
    record = server.client.get(f"/api/runs/{run_id}").json()
    while record["status"] == "running" and time.monotonic() < deadline:
        time.sleep(0.05)
        record = server.client.get(f"/api/runs/{run_id}").json()
    server.client.post("/api/run/reset")
    return {"timing": record["timing"], "load": fig}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="measurement per case (default 60)")
    parser.add_argument("--clients", type=int, default=20, help="stream clients (default 20)")
    parser.add_argument("--rate", type=float, default=100.0, help="requests per second (default 100)")
    args = parser.parse_args()
    # its stream clients are one credential (token-less, this machine): admit them all (default 8)
    server = ServerProcess(Path(tempfile.mkdtemp(prefix="flexarm-soak-")),
                           FLEXARM_STREAM_MAX_PER_CREDENTIAL=str(max(8, args.clients)))
    try:
        scheduler = server.client.get("/api/health").json()["scheduler"]
        cases = {name: measure(server, args.seconds, load=load, clients=args.clients, rate=args.rate)
                 for name, load in (("idle (run, no clients)", False), ("loaded", True))}
    finally:
        server.close()
    print(f"\nsoak, {args.seconds:g} s per case (+{WARMUP_S:g} s warm-up) at Ts = 2 ms; loop: {scheduler}; "
          f"load: {args.clients} stream clients + {args.rate:g} req/s (10% invalid PATCH)\n")
    header = (f"{'case':24} {'periods':>8} {'missed':>6} {'p50 µs':>7} {'p99 µs':>7} {'p99.9 µs':>9} "
              f"{'max µs':>9} {'server RSS MiB':>15} {'loop RSS MiB':>13}")
    print(header)
    print("-" * len(header))
    for name, case in cases.items():
        t, fig = case["timing"], case["load"]
        rss = {k: f"{fig.rss_start_kib[k] / 1024:.1f}->{fig.rss_end_kib[k] / 1024:.1f}" for k in ("server", "loop")}
        print(f"{name:24} {t['periods']:8d} {t['missed']:6d} {t['p50_us']:7.0f} {t['p99_us']:7.0f} "
              f"{t['p999_us']:9.0f} {t['max_us']:9.0f} {rss['server']:>15} {rss['loop']:>13}")
    idle, loaded = cases["idle (run, no clients)"]["timing"], cases["loaded"]["timing"]
    ratios = {key: loaded[key] / max(idle[key], 1.0) for key in ("p50_us", "p99_us", "p999_us", "max_us")}
    print("\nloaded / idle: " + ", ".join(f"{k} {v:.1f}x" for k, v in ratios.items())
          + "  (each floored at 1 µs; histogram resolution 1 µs)")
    fig = cases["loaded"]["load"]
    print(f"load: tried {fig.tried}, 2xx {fig.ok}, rejected 4xx {fig.rejected}, 5xx {fig.server_errors}, "
          f"transport errors {fig.transport_errors}, stream messages {fig.stream_messages}, "
          f"stream errors {len(fig.stream_errors)}")
    return 0 if fig.server_errors == 0 and fig.transport_errors == 0 and not fig.stream_errors else 1


if __name__ == "__main__":
    sys.exit(main())

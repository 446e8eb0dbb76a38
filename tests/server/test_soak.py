"""Short soak for CI: 20 stream clients and 100 requests/s against a live realtime run.

Asserts no errors, no 5xx and bounded memory growth; it reports (does not assert) the
loop's lateness, since machines running CI are shared and noisy. The long version is
``bench/bench_soak.py``.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.server.serverproc import ServerProcess
from tests.server.soakload import run_load

SOAK_S = float(os.environ.get("FLEXARM_SOAK_S", "15"))  # s of load after the warm-up
# Server: nothing in it grows with requests or samples (records go to disk, the stream holds
# the newest sample only). 16 MiB is a leak of >= 10 KiB per request over the 1500 of a 15 s
# soak, or of >= 2 KiB per sample, while the allocator's own drift stays well under it.
SERVER_GROWTH_KIB = 16 * 1024
# Loop: the run's in-memory recorder grows by design, 11 float64 per sample (88 B; a summary
# needs the whole run), plus one tuple per sample of the open chunk; 2 MiB slack on top.
LOOP_GROWTH_PER_SAMPLE_KIB = 88 / 1024
LOOP_SLACK_KIB = 2 * 1024
TS = 2e-3  # s
# the load generator must keep its 100/s on this machine: not beside another worker
pytestmark = pytest.mark.timing


def test_soak_20_streams_100_requests_per_s(tmp_path: Path) -> None:
    # its 20 stream clients are one credential (token-less, this machine): admit them all (default 8)
    server = ServerProcess(tmp_path, FLEXARM_STREAM_MAX_PER_CREDENTIAL="20")
    try:
        run_id = server.client.post("/api/run/start", json={"duration_s": SOAK_S + 120}).json()["run_id"]
        fig = run_load(server.url, server.ws_url, seconds=SOAK_S,
                       pids={"server": server.pid, "loop": server.loop_pid})
        assert server.client.post("/api/run/stop").status_code == 200
        record = server.client.get(f"/api/runs/{run_id}").json()
        for _ in range(200):  # the stop is applied at the next sample; the record closes after
            if record["status"] != "running":
                break
            record = server.client.get(f"/api/runs/{run_id}").json()
        assert server.client.get("/api/health").json()["loop_alive"]
    finally:
        server.close()
    timing = record["timing"]
    growth = {name: fig.rss_end_kib[name] - fig.rss_start_kib[name] for name in fig.rss_start_kib}
    print(f"\nsoak {fig.seconds:.1f} s: tried {fig.tried}, 2xx {fig.ok}, rejected (4xx) {fig.rejected}, "
          f"5xx {fig.server_errors}, transport errors {fig.transport_errors}, stream messages "
          f"{fig.stream_messages}, stream errors {len(fig.stream_errors)}\n"
          f"RSS KiB start/end: {fig.rss_start_kib} / {fig.rss_end_kib}\n"
          f"lateness µs p50 {timing['p50_us']} p99 {timing['p99_us']} p99.9 {timing['p999_us']} "
          f"max {timing['max_us']}, missed {timing['missed']} of {timing['periods']}")
    assert record["status"] == "stopped"
    assert fig.server_errors == 0 and fig.transport_errors == 0 and not fig.stream_errors, fig
    # offered 100/s open loop: nearly all were sent (the generator shares this machine)
    assert fig.tried >= 0.9 * 100 * SOAK_S
    assert fig.ok + fig.rejected == fig.tried
    assert fig.rejected >= fig.tried // 10 - 1  # the deliberately invalid PATCHes, all turned away
    assert growth["server"] <= SERVER_GROWTH_KIB, growth
    samples_in_window = fig.seconds / TS
    assert growth["loop"] <= samples_in_window * LOOP_GROWTH_PER_SAMPLE_KIB + LOOP_SLACK_KIB, growth

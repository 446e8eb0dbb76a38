"""WS /api/stream during a realtime run sends the loop's own samples: none skipped, none twice.

A stream of rate r is due the sample that opens each slot k / r of run time; with Ts = 2 ms a
500 Hz stream is due every sample. Counted against the run times in the messages (t = steps *
Ts, the loop's sample clock), not against the wall clock, so the machine's load cannot make it
pass or fail: a producer that reads the newest sample when it wakes skips the samples written
while it was late and repeats one when it wakes twice between two samples.
"""

from __future__ import annotations

import itertools
import json
import math
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from websockets.sync.client import connect

from server.api import stream_hub
from server.api.stream_hub import SLOT_EPS
from tests.server.conftest import LiveServer, settings_for, wait_for

SAMPLE_TIME_S = 2e-3
#: 500 Hz: every sample; 100 Hz: every fifth; 300 Hz: a slot grid that is no multiple of Ts
RATES_HZ = (500.0, 100.0, 300.0)
RUN_SECONDS_READ = 2.0  # of run time per stream: 1,000 samples at 500 Hz


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with pytest.MonkeyPatch.context() as patch:
        # a stream holds 30 s of frames, not HOLD_S: this server shares the test's process (and
        # its GIL) with the readers on a loaded machine, and a reader that lags is decimated by
        # design; here only the producer may lose a sample, so a lag must not
        patch.setattr(stream_hub, "HOLD_S", 30.0)
        # api_silence_s=0: a loaded machine may stall this process's event loop past the 1 s rule,
        # which would end the run the streams are counted on (the rule has tests of its own)
        server = LiveServer(settings_for(Path(tmp_path_factory.mktemp("samples")),
                                         sample_time_s=SAMPLE_TIME_S, api_silence_s=0.0)).start()
        yield server
        server.stop()


def read_run(url: str, rate_hz: float, run_id: str, out: list[dict[str, Any]]) -> None:
    """The messages of ``run_id`` while it runs, until RUN_SECONDS_READ of its run time are read."""
    with connect(f"{url}/api/stream?rate_hz={rate_hz:g}", open_timeout=10) as ws:
        first_t: float | None = None
        while True:
            msg = json.loads(ws.recv(timeout=10))
            if msg.get("run_id") != run_id or "t" not in msg:
                continue
            if msg.get("phase") != "running":
                return  # the run ended: what was read is checked
            out.append(msg)
            first_t = msg["t"] if first_t is None else first_t
            if msg["t"] - first_t >= RUN_SECONDS_READ:
                return


def test_a_stream_gets_each_sample_it_is_due_none_skipped_none_twice(live: LiveServer) -> None:
    started = live.client.post("/api/run/start", json={"duration_s": 120.0})
    assert started.status_code == 200, started.text
    run_id = started.json()["run_id"]
    try:
        wait_for(lambda: (live.state().get("t") or 0.0) > 0.05, what="the run to advance")
        got: dict[float, list[dict[str, Any]]] = {rate: [] for rate in RATES_HZ}
        readers = [threading.Thread(target=read_run, args=(live.ws_url, rate, run_id, got[rate]), daemon=True)
                   for rate in RATES_HZ]  # at once: a reader that waits its turn would fall behind
        for reader in readers:
            reader.start()
        for reader in readers:
            reader.join(60)
        assert live.state()["run_id"] == run_id and live.state()["phase"] == "running"
    finally:
        live.client.post("/api/run/stop")
    for rate, messages in got.items():
        times = [m["t"] for m in messages]
        assert times and times[-1] - times[0] >= RUN_SECONDS_READ, f"{rate:g} Hz: the reader ended early"
        # the slot each message's sample opened (the hub's own rule, SLOT_EPS of a slot for t's rounding)
        slots = [math.floor(t * rate + SLOT_EPS) for t in times]
        steps = [b - a for a, b in itertools.pairwise(slots)]
        skipped = sum(s - 1 for s in steps if s > 1)
        repeated = sum(1 for s in steps if s < 1)
        assert (skipped, repeated) == (0, 0), (
            f"{rate:g} Hz: {len(messages)} messages over run time {times[0]:.3f}-{times[-1]:.3f} s, "
            f"{skipped} slots skipped and {repeated} sent twice")
        # and, after the first (the stream opened mid-slot), each is its slot's first sample
        samples = [round(t / SAMPLE_TIME_S) for t in times]
        expected = [math.ceil((slot - SLOT_EPS) / rate / SAMPLE_TIME_S - SLOT_EPS) for slot in slots]
        assert samples[1:] == expected[1:], f"{rate:g} Hz: a message is not the first sample of its slot"
        if rate == 1 / SAMPLE_TIME_S:
            assert len(messages) == samples[-1] - samples[0] + 1  # every loop sample of the span

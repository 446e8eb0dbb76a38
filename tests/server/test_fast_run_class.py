"""A fast-mode run sets the loop's real-time class aside for its length and takes it back at its end:
a run that never sleeps must not hold a CPU that another server's SCHED_FIFO loop is pinned to."""

from __future__ import annotations

import dataclasses
import os
import threading

import pytest

from flexarm_core import Config
from flexarm_core.control.plan import prepare_run
from server.rt import messages as m
from server.rt.engine import Engine
from tests.server.conftest import LiveServer, wait_for


def test_a_fast_run_leaves_sched_fifo_for_its_length_and_the_loop_takes_it_back() -> None:
    ended = threading.Event()
    engine = Engine(m.LoopSpec(), on_rows=lambda serial, rows: None, on_run_ended=lambda event: ended.set())
    engine.start()
    try:
        if not engine.scheduler.startswith("SCHED_FIFO"):
            pytest.skip(f"no real-time scheduling here ({engine.scheduler})")
        pid = engine.pid
        assert pid is not None and os.sched_getscheduler(pid) == os.SCHED_FIFO
        config = Config()
        config = dataclasses.replace(config, run=dataclasses.replace(config.run, duration=3600.0))  # outlasts the test
        engine.request(lambda req: m.Start(req, 1, config, "fast", 0, m.BackendSpec(), prepare_run(config)),
                       timeout_s=30)
        assert os.sched_getscheduler(pid) == os.SCHED_OTHER  # set aside before the start was answered
        engine.request(lambda req: m.Stop(req), timeout_s=30)
        wait_for(ended.is_set, timeout_s=30, what="the run's end")
        assert os.sched_getscheduler(pid) == os.SCHED_FIFO
        assert os.sched_getparam(pid).sched_priority == m.LoopSpec().rt_priority
        # a realtime run keeps it throughout
        ended.clear()
        engine.request(lambda req: m.Start(req, 2, config, "realtime", 0, m.BackendSpec(), prepare_run(config)),
                       timeout_s=30)
        assert os.sched_getscheduler(pid) == os.SCHED_FIFO
        engine.request(lambda req: m.Stop(req), timeout_s=30)
        wait_for(ended.is_set, timeout_s=30, what="the run's end")
    finally:
        engine.stop()


def test_a_records_scheduler_says_what_its_run_ran_under(live: LiveServer) -> None:
    granted = live.client.get("/api/health").json()["scheduler"]
    if not granted.startswith("SCHED_FIFO"):
        pytest.skip(f"no real-time scheduling here ({granted})")
    ran: dict[str, str] = {}
    for mode in ("fast", "realtime"):
        started = live.client.post("/api/run/start", json={"mode": mode, "duration_s": 0.2})
        assert started.status_code == 200, started.text
        record = live.wait_run_status(started.json()["run_id"], {"finished"})
        ran[mode] = record["scheduler"]
    assert ran["realtime"] == granted
    assert ran["fast"] == f"SCHED_OTHER (a fast run; the loop's own between runs: {granted})"

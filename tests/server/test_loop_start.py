"""The loop process forked from a preloaded fork server (server.rt.parentage): it still goes with the server."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from server.rt import messages as m
from server.rt.engine import Engine
from server.rt.parentage import child_spec, loop_context
from tests.server.conftest import wait_for
from tests.server.serverproc import ServerProcess, gone


def _parent_of(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def _cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()


def test_a_killed_server_takes_its_fork_server_and_loop_with_it(tmp_path: Path) -> None:
    server = ServerProcess(tmp_path)
    try:
        fork_server = _parent_of(server.loop_pid)
        assert _parent_of(fork_server) == server.pid and "multiprocessing.forkserver" in _cmdline(fork_server)
        run_id = server.client.post("/api/run/start", json={"duration_s": 600.0}).json()["run_id"]
        wait_for(lambda: server.client.get(f"/api/runs/{run_id}").json()["samples"] > 100, what="samples")
        os.kill(server.pid, signal.SIGKILL)
        server.proc.wait(10)
        # 10 s: the fork server exits on its pipe's EOF at once; the loop then sees its parent change
        # within 256 periods (0.5 s) and ends its run at 0 V. Kept, the pipe's copy in the loop held
        # both alive for good.
        wait_for(lambda: gone(fork_server) and gone(server.loop_pid), timeout_s=10,
                 what="the fork server and the loop to exit with the server")
    finally:
        server.close()


def test_a_forked_loop_is_granted_its_scheduler_in_the_child() -> None:
    engine = Engine(m.LoopSpec(), on_rows=lambda serial, rows: None, on_run_ended=lambda ended: None)
    engine.start()
    try:
        pid = engine.pid
        assert pid is not None and _parent_of(pid) != os.getpid()  # forked by the fork server
        if not engine.scheduler.startswith("SCHED_FIFO"):
            pytest.skip(f"no real-time scheduling here ({engine.scheduler})")
        # what Ready reported is what the child holds: the fork server itself runs SCHED_OTHER
        assert os.sched_getscheduler(pid) == os.SCHED_FIFO
        assert os.sched_getscheduler(_parent_of(pid)) == os.SCHED_OTHER
    finally:
        engine.stop()


def test_a_child_watches_the_pid_its_parent_has() -> None:
    spec = m.LoopSpec(parent_pid=os.getpid())
    assert child_spec(loop_context("spawn"), spec) is spec  # spawned by the server: the server itself
    engine = Engine(spec, on_rows=lambda serial, rows: None, on_run_ended=lambda ended: None)
    engine.start()
    try:
        assert engine.pid is not None
        watched = child_spec(loop_context("forkserver"), spec).parent_pid
        assert watched != os.getpid() and _parent_of(engine.pid) == watched  # the fork server
    finally:
        engine.stop()


def test_an_unknown_start_method_is_refused_with_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match="start_method must be one of forkserver, spawn, not 'fork'"):
        Engine(m.LoopSpec(start_method="fork"), on_rows=lambda serial, rows: None, on_run_ended=lambda ended: None)

"""Cancel and delete against a full queue, a cancel during a spawn, and where job processes run."""

from __future__ import annotations

import os
import subprocess
import threading
from collections.abc import Iterator
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

import pytest

from server.jobs import placement as jobs_placement
from server.jobs.manager import JobManager, worker_cpus
from tests.server.conftest import LiveServer, settings_for, wait_for

pytestmark = pytest.mark.timeout(600)  # bounds for a loaded machine: job processes run at nice 10
LONG = {"duration_s": 60.0}  # ~30k samples: seconds of a worker's CPU, so it is caught running
QUEUED = 100  # jobs queued behind one running job, then each cancelled and deleted


class GatedSpawns:
    """Wraps the manager's spawn of a job process: records every process made, and (while
    ``hold`` is clear) keeps its spawn waiting, as a loaded machine's slow spawn would."""

    def __init__(self, manager: JobManager) -> None:
        self.inner = manager._start_process
        self.made: list[BaseProcess] = []
        self.spawning = threading.Event()
        self.hold = threading.Event()
        self.hold.set()

    def __call__(self, process: BaseProcess) -> None:
        self.made.append(process)
        self.spawning.set()
        self.hold.wait(120)
        self.inner(process)


@pytest.fixture
def live(tmp_path: Path) -> Iterator[tuple[LiveServer, GatedSpawns]]:
    server = LiveServer(settings_for(tmp_path, experiment_workers=1, job_max_live=QUEUED + 1)).start()
    manager: JobManager = server.app.state.jobs
    gate = GatedSpawns(manager)
    manager._start_process = gate  # type: ignore[method-assign]
    yield server, gate
    gate.hold.set()
    server.stop()


def idle(manager: JobManager) -> bool:
    """No runner thread left: every dispatched job has ended and its process been reaped."""
    with manager._lock:
        return not manager._runners


def test_a_job_cancelled_while_its_process_spawns_never_starts(live: tuple[LiveServer, GatedSpawns]) -> None:
    server, gate = live
    manager: JobManager = server.app.state.jobs
    gate.hold.clear()
    job = server.client.post("/api/experiments", json=[LONG]).json()
    assert gate.spawning.wait(60), "the job's runner never began to spawn its process"
    # the spawn is under way (held): the job is still queued, and the API answers beside it
    assert server.client.get(f"/api/jobs/{job['id']}", timeout=10).json()["state"] == "queued"
    cancelled = server.client.post(f"/api/jobs/{job['id']}/cancel", timeout=10).json()
    assert cancelled["state"] == "cancelled" and cancelled["started"] is None, cancelled
    gate.hold.set()  # the spawn completes after the cancel
    wait_for(lambda: idle(manager), timeout_s=60, what="the cancelled job's runner to end")
    after = server.client.get(f"/api/jobs/{job['id']}").json()
    assert after["state"] == "cancelled" and after["started"] is None and after["progress"]["done"] == 0
    (process,) = gate.made
    # exit code 0: the process ended by itself on the refused go-ahead, before any of the job's work
    # (a kill would read -9, a job that ran would have recorded a run)
    assert process.exitcode == 0, process.exitcode
    runs = server.client.get("/api/runs", params={"limit": 1000}).json()["runs"]
    assert not [r for r in runs if r.get("job") == job["id"]]


def test_cancel_and_delete_of_100_queued_jobs(live: tuple[LiveServer, GatedSpawns]) -> None:
    server, gate = live
    manager: JobManager = server.app.state.jobs
    running = server.client.post("/api/experiments", json=[LONG] * 3).json()
    wait_for(lambda: server.client.get(f"/api/jobs/{running['id']}").json()["state"] == "running",
             timeout_s=120, what="the first job to run")
    queued = [server.client.post("/api/sweeps", json={"random": 1, "rows": False}) for _ in range(QUEUED)]
    assert all(r.status_code == 202 for r in queued), [r.text for r in queued if r.status_code != 202][:1]
    ids = [r.json()["id"] for r in queued]
    for job_id in ids:
        body = server.client.post(f"/api/jobs/{job_id}/cancel").json()
        assert body["state"] == "cancelled" and body["started"] is None, body
    for job_id in ids:
        deleted = server.client.delete(f"/api/jobs/{job_id}")
        assert deleted.status_code == 200 and deleted.json()["state"] == "cancelled", deleted.text
        assert server.client.get(f"/api/jobs/{job_id}").status_code == 404
    listed = {j["id"] for j in server.client.get("/api/jobs", params={"limit": 1000}).json()["jobs"]}
    assert listed == {running["id"]}
    assert server.client.post(f"/api/jobs/{running['id']}/cancel").json()["state"] == "cancelled"
    wait_for(lambda: idle(manager), timeout_s=60, what="the runners to end")
    assert len(gate.made) == 1  # a process for the running job only: no cancelled queued job was spawned


def test_state_reports_the_placement_of_the_loop_and_the_workers(live: tuple[LiveServer, GatedSpawns]) -> None:
    server, _ = live
    job = server.client.post("/api/experiments", json=[LONG]).json()

    def running_worker() -> dict[str, Any] | None:  # once it has lowered itself (its guard's first act)
        placement: dict[str, Any] = server.state()["placement"]
        running = placement["workers"]["running"]
        return placement if running and running[0]["policy"] == "SCHED_BATCH" else None

    placement = wait_for(running_worker, timeout_s=120, what="a running job process in the placement")
    loop, workers = placement["loop"], placement["workers"]
    assert loop["pid"] == server.lab.engine.pid and loop["cpus"] == sorted(os.sched_getaffinity(loop["pid"]))
    assert loop["policy"] == kernel_policy(loop["pid"])  # what the kernel granted the loop, read back
    (worker,) = workers["running"]
    assert worker["cpus"] == workers["cpus"] and worker["nice"] == workers["nice"] == os.nice(0) + 10
    assert worker["policy"] == workers["policy"] == "SCHED_BATCH"
    spare = os.sched_getaffinity(0) - set(loop["cpus"])
    if spare:  # a pinned loop (SCHED_FIFO granted, two or more CPUs): the workers keep off its CPU
        assert loop["policy"].startswith("SCHED_FIFO") and len(loop["cpus"]) == 1
        assert set(workers["cpus"]) == spare
    else:
        assert set(workers["cpus"]) == os.sched_getaffinity(0)
    server.client.post(f"/api/jobs/{job['id']}/cancel")


def test_worker_cpus_keep_off_the_loop_when_one_is_spare() -> None:
    allowed = os.sched_getaffinity(0)
    assert worker_cpus(set()) == allowed
    assert worker_cpus(allowed) == allowed  # nothing to spare: anywhere rather than nowhere
    if len(allowed) >= 2:
        last = max(allowed)
        assert worker_cpus({last}) == allowed - {last}


def kernel_policy(pid: int) -> str:
    """The scheduling policy of ``pid`` as the kernel reports it, in the placement's words."""
    policy = os.sched_getscheduler(pid)
    if policy == os.SCHED_FIFO:
        return f"SCHED_FIFO priority {os.sched_getparam(pid).sched_priority}"
    return {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_BATCH: "SCHED_BATCH"}.get(policy, str(policy))


def test_placement_reads_the_loop_back_from_the_kernel(tmp_path: Path) -> None:
    """The loop's policy, priority and CPU set are what the kernel says of its pid now, not what was asked."""
    allowed = os.sched_getaffinity(0)
    child = subprocess.Popen(["sleep", "60"])
    try:
        try:
            os.sched_setscheduler(child.pid, os.SCHED_FIFO, os.sched_param(7))
        except PermissionError:
            pytest.skip("SCHED_FIFO needs CAP_SYS_NICE")
        os.sched_setaffinity(child.pid, {max(allowed)})
        jobs = JobManager(tmp_path, avoid_cpus=lambda: {max(allowed)})
        loop = jobs_placement.describe(child.pid, jobs)["loop"]
        assert loop == {"pid": child.pid, "cpus": [max(allowed)], "policy": "SCHED_FIFO priority 7"}
        # changed behind its back: the next report follows the kernel
        os.sched_setscheduler(child.pid, os.SCHED_OTHER, os.sched_param(0))
        os.sched_setaffinity(child.pid, allowed)
        loop = jobs_placement.describe(child.pid, jobs)["loop"]
        assert loop == {"pid": child.pid, "cpus": sorted(allowed), "policy": "SCHED_OTHER"}
    finally:
        child.kill()
        child.wait()

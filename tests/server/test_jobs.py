"""Jobs (POST /api/experiments, /api/sweeps -> /api/jobs/{id}): contract, budgets, cancel, orphans."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from flexarm_core import Config
from server.jobs.budget import SAMPLE_BYTES
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.serverproc import ServerProcess, gone

#: small budgets, so that over-budget requests are cheap to make (and quick even where unchecked)
pytestmark = pytest.mark.timeout(900)  # bounds for a loaded machine: job processes run at nice 10
MAX_SAMPLES = 200_000
# samples of one run of the default length at the default 2 ms (a sweep's runs), and the most such runs the
# work budget takes
RUN_SAMPLES = round(Config().run.duration / Config().run.sample_time) + 1
SWEEP_FITS = MAX_SAMPLES // RUN_SAMPLES
MAX_DISK = 113_000 * SAMPLE_BYTES  # bytes: 113k samples of the record's row (10 MB at 11 columns)
JOB_KEYS = {"id", "kind", "state", "progress", "created", "started", "ended", "result", "error"}
LONG = {"duration_s": 60.0}  # ~30k samples: a few seconds of a worker's CPU, so it is caught running


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    settings = settings_for(Path(tmp_path_factory.mktemp("jobs")), job_max_samples=MAX_SAMPLES,
                            job_max_disk_bytes=MAX_DISK)
    server = LiveServer(settings).start()
    yield server
    server.stop()


def wait_job(client: httpx.Client, job_id: str, states: set[str], timeout_s: float = 600) -> dict[str, Any]:
    def probe() -> dict[str, Any] | None:
        body: dict[str, Any] = client.get(f"/api/jobs/{job_id}").json()
        return body if body["state"] in states else None
    return wait_for(probe, timeout_s=timeout_s, what=f"job {job_id} to be {states}")


def job_process_pid(live: LiveServer, job_id: str) -> int:
    """The pid of the job's process (white box: the manager's record of it)."""
    def probe() -> int | None:
        job = live.app.state.jobs._jobs[job_id]
        return job.process.pid if job.process is not None and job.process.pid else None
    return wait_for(probe, timeout_s=120, what="the job's process to start")


def test_experiments_answer_202_with_a_job_and_the_result(live: LiveServer) -> None:
    specs = [{"scenario": "paper-exp1", "seed": 1, "duration_s": 1.0},
             {"params": {"controller": {"omega0_initial": 20.0}}, "seed": 2, "duration_s": 1.0}]
    response = live.client.post("/api/experiments", json=specs)
    assert response.status_code == 202, response.text
    job = response.json()
    assert set(job) == JOB_KEYS and job["kind"] == "experiments" and job["state"] in {"queued", "running"}
    assert response.headers["location"] == f"/api/jobs/{job['id']}"
    assert job["progress"] == {"done": 0, "total": 2} and job["result"] is None and job["error"] is None
    done = wait_job(live.client, job["id"], {"done", "failed"})
    assert done["state"] == "done", done
    assert done["progress"] == {"done": 2, "total": 2} and done["started"] and done["ended"]
    assert [r["seed"] for r in done["result"]] == [1, 2]
    for result in done["result"]:
        assert math.isclose(result["summary"]["omega0_estimate"], 15.2, rel_tol=0.01)  # paper: 15.2
        record = live.client.get(f"/api/runs/{result['run_id']}").json()
        assert record["kind"] == "experiment" and record["status"] == "finished" and record["job"] == job["id"]
    listed = live.client.get("/api/jobs", params={"limit": 1}).json()
    assert listed["total"] >= 1 and listed["limit"] == 1 and len(listed["jobs"]) == 1
    assert listed["jobs"][0]["id"] == job["id"] and "result" not in listed["jobs"][0]  # newest first, small


def test_bad_specs_are_422_before_any_job(live: LiveServer) -> None:
    before = live.client.get("/api/jobs").json()["total"]
    bad = live.client.post("/api/experiments", json=[{}, {"params": {"plant": {"tip_mass": -1}}}])
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][0] == "body[1]"
    assert live.client.get("/api/jobs").json()["total"] == before


@pytest.mark.parametrize(("path", "body", "budget", "requested"), [
    # 600 s at 2 ms: 300,001 samples > 200,000
    ("/api/experiments", [{"duration_s": 600.0}], "work", 300_001),
    # the request, 200 runs of an hour at 0.5 ms: 1.44e9 samples
    ("/api/experiments", [{"duration_s": 3600.0, "params": {"run": {"sample_time": 5e-4}}}] * 200, "work",
     200 * 7_200_001),
    # 150,001 samples fit the work budget, but not the disk budget of 113k samples
    ("/api/experiments", [{"duration_s": 300.0}], "disk", 150_001 * SAMPLE_BYTES),
    # one run more than fit: (SWEEP_FITS + 1) x RUN_SAMPLES samples
    ("/api/sweeps", {"random": SWEEP_FITS + 1}, "work", (SWEEP_FITS + 1) * RUN_SAMPLES),
])
def test_over_budget_is_422_naming_the_budget(live: LiveServer, path: str, body: object, budget: str,
                                              requested: int) -> None:
    before = live.client.get("/api/jobs").json()["total"]
    response = live.client.post(path, json=body, timeout=300)
    assert response.status_code == 422, response.text[:300]
    (item,) = response.json()["detail"]
    assert item["budget"] == budget and item["requested"] == requested
    assert item["limit"] == (MAX_SAMPLES if budget == "work" else MAX_DISK)
    setting = "FLEXARM_JOB_MAX_SAMPLES" if budget == "work" else "FLEXARM_JOB_MAX_DISK_BYTES"
    assert f"{budget} budget" in item["msg"] and setting in item["msg"] and f"{requested:,}" in item["msg"]
    assert item["msg"].startswith(item["field"])
    assert live.client.get("/api/jobs").json()["total"] == before  # nothing queued


def test_cancel_kills_the_job_and_leaves_no_half_written_record(live: LiveServer) -> None:
    runs_dir = live.settings.data_dir / "runs"
    first = live.client.post("/api/experiments", json=[LONG] * 3).json()
    pid = job_process_pid(live, first["id"])
    # below the API: nice 10, SCHED_BATCH (set by the process itself, first thing)
    wait_for(lambda: os.sched_getscheduler(pid) == os.SCHED_BATCH, timeout_s=60, what="SCHED_BATCH")
    assert os.getpriority(os.PRIO_PROCESS, pid) == os.getpriority(os.PRIO_PROCESS, 0) + 10
    # the API keeps answering, and a second job is accepted at once (queued behind the first)
    second = live.client.post("/api/experiments", json=[LONG], timeout=5)
    assert second.status_code == 202 and second.json()["state"] == "queued"
    assert live.client.get("/api/state", timeout=5).status_code == 200
    queued = live.client.post(f"/api/jobs/{second.json()['id']}/cancel").json()
    assert queued["state"] == "cancelled" and queued["started"] is None
    cancelled = live.client.post(f"/api/jobs/{first['id']}/cancel")
    assert cancelled.status_code == 200 and cancelled.json()["state"] == "cancelled", cancelled.text
    assert cancelled.json()["ended"] and cancelled.json()["result"] is None
    assert gone(pid)  # killed and waited for before the answer
    assert live.client.get(f"/api/jobs/{first['id']}").json()["state"] == "cancelled"
    wait_for(lambda: not [p for p in runs_dir.iterdir() if p.name.startswith(".")], timeout_s=10,
             what="the staged records of the cancelled job to be removed")
    for meta in live.client.get("/api/runs", params={"limit": 1000}).json()["runs"]:
        if meta.get("job") == first["id"]:  # a run finished before the cancel: complete
            assert meta["status"] == "finished" and meta["samples"] == round(60.0 / 2e-3) + 1
    # an ended job stays as it ended; an unknown one is a 404
    assert live.client.post(f"/api/jobs/{first['id']}/cancel").json()["state"] == "cancelled"
    assert live.client.post("/api/jobs/no-such-job/cancel").status_code == 404
    assert live.client.delete("/api/jobs/no-such-job").status_code == 404
    assert live.client.get("/api/jobs/no-such-job").status_code == 404


def test_delete_cancels_a_live_job_and_forgets_it(live: LiveServer) -> None:
    # schemathesis' stateful phase (ST301) found DELETE answering 200 and the job still there
    job = live.client.post("/api/experiments", json=[LONG] * 2).json()
    pid = job_process_pid(live, job["id"])
    deleted = live.client.delete(f"/api/jobs/{job['id']}")
    assert deleted.status_code == 200 and deleted.json()["state"] == "cancelled", deleted.text
    assert gone(pid)  # cancelled (killed and reaped) before it is forgotten
    assert live.client.get(f"/api/jobs/{job['id']}").status_code == 404
    assert live.client.delete(f"/api/jobs/{job['id']}").status_code == 404
    assert job["id"] not in [j["id"] for j in live.client.get("/api/jobs").json()["jobs"]]


def test_an_empty_experiments_list_is_refused(live: LiveServer) -> None:
    before = live.client.get("/api/jobs").json()["total"]
    refused = live.client.post("/api/experiments", json=[])
    assert refused.status_code == 422 and "at least 1" in refused.text, refused.text
    assert live.client.get("/api/jobs").json()["total"] == before  # nothing queued


def test_sweep_job_can_be_cancelled(live: LiveServer) -> None:
    job = live.client.post("/api/sweeps", json={"random": SWEEP_FITS}).json()  # within the 200,000-sample budget
    assert job["kind"] == "sweep" and job["progress"]["total"] == SWEEP_FITS
    pid = job_process_pid(live, job["id"])
    assert live.client.post(f"/api/jobs/{job['id']}/cancel").json()["state"] == "cancelled"
    assert gone(pid)


def _children(pid: int) -> set[int]:
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except (FileNotFoundError, ProcessLookupError):
                continue
            if int(fields[1]) == pid:
                out.add(int(entry.name))
    return out


_NOT_JOBS = ("multiprocessing.resource_tracker", "multiprocessing.forkserver")


def _cmdline(pid: int) -> str:
    try:
        return (Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")).decode()
    except FileNotFoundError:
        return ""


@pytest.mark.slow
@pytest.mark.timing  # a bound on the wall clock (2 s): not beside another worker's load
def test_job_processes_die_with_a_killed_server(tmp_path: Path) -> None:
    server = ServerProcess(tmp_path)
    pids: set[int] = set()
    try:
        # the old API answered only when the work was done: do not wait for it
        with contextlib.suppress(httpx.ReadTimeout):
            server.client.post("/api/experiments", json=[{"duration_s": 120.0}] * 2, timeout=3)

        def workers() -> set[int] | None:  # the server's children but its loop, multiprocessing's tracker
            found = {p for p in _children(server.pid)  # and the fork server the loop is forked from
                     if p != server.loop_pid and not any(name in _cmdline(p) for name in _NOT_JOBS)}
            return found or None

        pids = wait_for(workers, timeout_s=120, what="the job's worker process")
        time.sleep(0.5)  # let it get into the computation
        os.kill(server.pid, signal.SIGKILL)
        # 2 s: the kernel's death signal acts at once; the parent watch polls every 0.25 s
        wait_for(lambda: all(gone(p) for p in pids), timeout_s=2.0,
                 what=f"the job processes {sorted(pids)} to die with the server")
    finally:
        server.close()
        for pid in pids:  # an orphan left by a failure must not outlive the test
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)

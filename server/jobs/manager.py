"""Jobs: long work (experiments, sweeps) queued, run in their own processes, cancellable.

Each job runs in one spawned process (:mod:`server.jobs.worker`), started and
watched by a runner thread of the server; at most ``max_running`` jobs run at
once, the rest wait in order. Cancelling kills the job's process and keeps the job (state
``cancelled``); deleting cancels it and forgets it. A job's process dies with the server.
Ended jobs are kept (newest ``keep_ended``) for their result.
Results are kept as JSON text (made in the job's process), so 50 kept sweep results
of 20,000 rows each stay within ~300 MB.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import multiprocessing as mp
import os
import pickle
import secrets
import threading
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any, Literal

from server.jobs import guard
from server.records.store import RunStore, utc_now

Kind = Literal["experiments", "sweep"]
State = Literal["queued", "running", "done", "failed", "cancelled"]
LIVE: frozenset[str] = frozenset({"queued", "running"})
KILL_WAIT_S = 10.0  # a SIGKILLed process is gone in milliseconds; this only bounds a stuck join


class JobQueueFullError(RuntimeError):
    """Too many jobs waiting or running: refused (HTTP 429)."""


def new_job_id() -> str:
    """``20240131T120000-1a2b3c4d``: UTC creation time plus a random suffix (sortable, unique)."""
    return f"{dt.datetime.now(dt.UTC):%Y%m%dT%H%M%S}-{secrets.token_hex(4)}"


@dataclass
class Job:
    """One job; :meth:`body` is what the API shows."""

    id: str
    kind: Kind
    total: int
    payload: dict[str, Any]
    #: run ids an experiments job may record (removed from staging unless published)
    run_ids: list[str] = field(default_factory=list)
    state: State = "queued"
    done: int = 0
    created: str = field(default_factory=utc_now)
    started: str | None = None
    ended: str | None = None
    #: the result as JSON text, made in the job's process: a sweep's 20,000 rows are ~6 MB
    #: as text, but several times that as Python objects kept for every ended job
    result_json: str | None = None
    error: str | None = None
    process: BaseProcess | None = None

    def summary(self) -> dict[str, Any]:
        """Everything but the result."""
        return {"id": self.id, "kind": self.kind, "state": self.state,
                "progress": {"done": self.done, "total": self.total}, "created": self.created,
                "started": self.started, "ended": self.ended, "error": self.error}

    def body_json(self) -> str:
        """The job's body as JSON text, ``result`` included (``null`` until done)."""
        return json.dumps(self.summary())[:-1] + f', "result": {self.result_json or "null"}}}'


class JobManager:
    """Thread-safe queue and runner of jobs for one server (create in the lifespan, then :meth:`close`)."""

    def __init__(self, data_dir: Path, *, max_running: int = 1, max_live: int = 32, keep_ended: int = 50) -> None:
        self.store = RunStore(data_dir)
        self.max_running = max_running
        self.max_live = max_live
        self.keep_ended = keep_ended
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._jobs: dict[str, Job] = {}  # insertion order = creation order
        self._queue: deque[Job] = deque()
        self._runners: set[threading.Thread] = set()
        self._closed = False

    # ---- the API's side ----
    def submit(self, kind: Kind, payload: dict[str, Any], *, total: int, run_ids: Iterable[str] = ()) -> Job:
        """Queue a job (it starts as soon as a slot is free); JobQueueFullError if too many are live."""
        job = Job(new_job_id(), kind, total, payload, list(run_ids))
        with self._lock:
            live = sum(1 for j in self._jobs.values() if j.state in LIVE)
            if self._closed or live >= self.max_live:
                raise JobQueueFullError(f"{live} jobs are queued or running (at most {self.max_live}); "
                                   "wait for one to end or cancel one: POST /api/jobs/{id}/cancel")
            self._jobs[job.id] = job
            self._queue.append(job)
            self._dispatch()
        return job

    def get(self, job_id: str) -> str | None:
        """The job's body as JSON text, or None for an unknown id."""
        with self._lock:
            job = self._jobs.get(job_id)
            return job.body_json() if job else None

    def page(self, *, limit: int, offset: int) -> tuple[int, list[dict[str, Any]]]:
        """(number of jobs, :meth:`Job.summary` of ``limit`` of them from ``offset``), newest first."""
        with self._lock:
            jobs = list(reversed(self._jobs.values()))
            return len(jobs), [j.summary() for j in jobs[offset:offset + limit]]

    def cancel(self, job_id: str) -> str | None:
        """Cancel a queued or running job (its process is killed and reaped before this returns);
        an ended job is left as it is. None for an unknown id. Blocks briefly: call off the event loop."""
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                return None
            process = self._end(job, "cancelled") if job.state in LIVE else None
        if process is not None:
            _kill(process)
        self._discard_unpublished(job)
        with self._lock:
            return job.body_json()

    def delete(self, job_id: str) -> str | None:
        """Cancel the job if it is live, then forget it (a later GET is a 404); returns its last
        body, or None for an unknown id. The runs a done experiments job recorded stay: they are
        records of their own. Blocks briefly: call off the event loop."""
        body = self.cancel(job_id)
        with self._lock:
            self._jobs.pop(job_id, None)
        return body

    def close(self) -> None:
        """Cancel every live job and wait for the runner threads (server shutdown)."""
        with self._lock:
            self._closed = True
            processes = [self._end(j, "cancelled", error="the server stopped") for j in self._jobs.values()
                         if j.state in LIVE]
            runners = list(self._runners)
        for process in processes:
            if process is not None:
                _kill(process)
        for runner in runners:
            runner.join(KILL_WAIT_S)

    # ---- internals ----
    def _end(self, job: Job, state: State, *, error: str | None = None) -> BaseProcess | None:
        """Mark ``job`` ended (lock held); returns its process to kill, if it has one."""
        if job in self._queue:
            self._queue.remove(job)
        job.state, job.ended, job.error = state, utc_now(), error or job.error
        process, job.process = job.process, None
        return process

    def _dispatch(self) -> None:
        """Start queued jobs while slots are free (lock held)."""
        while self._queue and len(self._runners) < self.max_running and not self._closed:
            job = self._queue.popleft()
            runner = threading.Thread(target=self._run, args=(job,), name=f"job-{job.id}", daemon=True)
            self._runners.add(runner)
            job.state, job.started = "running", utc_now()
            # the process is started by its runner thread, which outlives it: PR_SET_PDEATHSIG
            # fires when the *thread* that forked the child ends, so it must not be a short-lived one
            runner.start()

    def _run(self, job: Job) -> None:
        receiver, sender = self._ctx.Pipe(duplex=False)
        blob = pickle.dumps((job.id, job.kind, job.payload))
        process = self._ctx.Process(target=guard.main, args=(sender, blob, os.getpid()),
                                    name=f"flexarm-job-{job.id}", daemon=True)
        with self._lock:
            if job.state == "running":
                job.process = process
                process.start()
        sender.close()
        outcome: tuple[State, Any] | None = None
        if process.pid is not None:
            outcome = self._follow(job, receiver)
            process.join()
        receiver.close()
        with self._lock:
            if job.state == "running":  # not cancelled meanwhile
                state, value = outcome or (
                    "failed", f"the job's process ended without a result (exit code {process.exitcode})")
                self._end(job, state, error=value if state == "failed" else None)
                if state == "done":
                    job.result_json, job.done = value, job.total
            self._runners.discard(threading.current_thread())
            self._forget_old()
            self._dispatch()
        if job.state != "done":
            self._discard_unpublished(job)

    def _follow(self, job: Job, receiver: Any) -> tuple[State, Any] | None:
        """Read the process's reports until its result, its error or its end (EOF)."""
        with contextlib.suppress(EOFError, OSError):
            while True:
                message = receiver.recv()
                if message[0] == "progress":
                    with self._lock:
                        job.done = int(message[1])
                elif message[0] == "result":
                    return "done", message[1]
                else:
                    return "failed", str(message[1])
        return None

    def _discard_unpublished(self, job: Job) -> None:
        for run_id in job.run_ids:
            self.store.discard_staged(run_id)

    def _forget_old(self) -> None:
        """Drop the oldest ended jobs past ``keep_ended`` (lock held)."""
        ended = [j.id for j in self._jobs.values() if j.state not in LIVE]
        for job_id in ended[: max(0, len(ended) - self.keep_ended)]:
            del self._jobs[job_id]


def _kill(process: BaseProcess) -> None:
    """SIGKILL ``process`` and reap it. Its runner thread may be joining it too: whichever
    waitpid comes second gets ECHILD, which multiprocessing takes as "no status", and the
    runner ignores the status of a cancelled job."""
    with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
        process.kill()
        process.join(KILL_WAIT_S)

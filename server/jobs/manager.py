"""Jobs: long work (experiments, sweeps) queued, run in their own processes, cancellable.

Each job runs in one spawned process (:mod:`server.jobs.worker`), started and
watched by a runner thread of the server; at most ``max_running`` jobs run at
once, the rest wait in order. Cancelling kills the job's process and keeps the job (state
``cancelled``); deleting cancels it and forgets it. A job's process dies with the server.

Cancel and delete take the lock for dictionary operations only, so they answer in the same
time whatever the queue holds: a spawn (tens to hundreds of milliseconds on a loaded machine,
more when the job's arguments overflow the pipe to the child) happens outside the lock. A job
stays ``queued`` until its process has been spawned *and* the manager, under the lock, has seen
it still wanted; only then does the process get its go-ahead (:func:`server.jobs.guard.main`
waits for it) and the job its ``started`` time. A job cancelled while queued therefore never
runs a line of its work, even when the cancel lands while its process is being spawned.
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
from collections.abc import Callable, Iterable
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

    def __init__(self, data_dir: Path, *, max_running: int = 1, max_live: int = 32, keep_ended: int = 50,
                 avoid_cpus: Callable[[], set[int]] = set) -> None:
        self.store = RunStore(data_dir)
        self.max_running = max_running
        self.max_live = max_live
        self.keep_ended = keep_ended
        #: the CPUs the job processes keep off (the loop's), asked at each spawn: the loop may restart
        self.avoid_cpus = avoid_cpus
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._jobs: dict[str, Job] = {}  # insertion order = creation order
        #: the queued jobs in order, by id: removing one is O(1) (a deque's remove was a scan)
        self._queue: dict[str, Job] = {}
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
            self._queue[job.id] = job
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

    def running_pids(self) -> list[int]:
        """The pids of the job processes running now."""
        with self._lock:
            return [j.process.pid for j in self._jobs.values() if j.process is not None and j.process.pid]

    def cancel(self, job_id: str) -> str | None:
        """Cancel a queued or running job (a running one's process is killed and reaped before this
        returns; a queued one never starts); an ended job is left as it is. None for an unknown id.
        Blocks briefly (the reaping of a killed process): call off the event loop."""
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
        self._queue.pop(job.id, None)
        job.state, job.ended, job.error = state, utc_now(), error or job.error
        process, job.process = job.process, None
        return process

    def _dispatch(self) -> None:
        """Hand queued jobs to runner threads while slots are free (lock held).

        The job stays ``queued`` (cancellable as such) until its runner has spawned its process."""
        while self._queue and len(self._runners) < self.max_running and not self._closed:
            job = self._queue.pop(next(iter(self._queue)))
            runner = threading.Thread(target=self._run, args=(job,), name=f"job-{job.id}", daemon=True)
            self._runners.add(runner)
            # the process is started by its runner thread, which outlives it: PR_SET_PDEATHSIG
            # fires when the *thread* that forked the child ends, so it must not be a short-lived one
            runner.start()

    def _run(self, job: Job) -> None:
        outcome: tuple[State, Any] | None = None
        process: BaseProcess | None = None
        started = False
        if job.state == "queued":  # not cancelled since it was dispatched (a stale read only costs a spawn)
            receiver, sender = self._ctx.Pipe(duplex=False)
            go_receiver, go_sender = self._ctx.Pipe(duplex=False)
            blob = pickle.dumps((job.id, job.kind, job.payload))
            cpus = worker_cpus(self.avoid_cpus())
            process = self._ctx.Process(target=guard.main, args=(sender, go_receiver, blob, os.getpid(), cpus),
                                        name=f"flexarm-job-{job.id}", daemon=True)
            spawn_error: str | None = None
            try:
                self._start_process(process)  # outside the lock: the API answers while a process spawns
            except Exception as exc:  # e.g. no more processes: the job fails, the runner goes on
                spawn_error = f"the job's process could not be started: {type(exc).__name__}: {exc}"
                process = None
            sender.close()
            go_receiver.close()
            with self._lock:
                if job.state == "queued" and process is not None:  # still wanted: a cancel now kills it
                    job.state, job.started, job.process = "running", utc_now(), process
                    started = True
                elif job.state == "queued":
                    self._end(job, "failed", error=spawn_error)
            with contextlib.suppress(OSError):
                go_sender.send(started)  # False, or no answer at all: the process exits without working
            go_sender.close()
            if started and process is not None:
                outcome = self._follow(job, receiver)
                process.join()
            elif process is not None:  # it ends by itself on the refusal (the guard is the standard library only)
                process.join(KILL_WAIT_S)
                _kill(process)
            receiver.close()
        with self._lock:
            if job.state == "running":  # not cancelled meanwhile
                exitcode = process.exitcode if process is not None else None
                state, value = outcome or (
                    "failed", f"the job's process ended without a result (exit code {exitcode})")
                self._end(job, state, error=value if state == "failed" else None)
                if state == "done":
                    job.result_json, job.done = value, job.total
            self._runners.discard(threading.current_thread())
            self._forget_old()
            self._dispatch()
        if job.state != "done":
            self._discard_unpublished(job)

    def _start_process(self, process: BaseProcess) -> None:
        """Spawn a job's process (a seam: a test delays it to land a cancel in the middle)."""
        process.start()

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


def worker_cpus(avoid: set[int]) -> set[int] | None:
    """The CPUs a job process may use: this process's, but ``avoid`` (the loop's) when one is left
    over; None where the OS has no affinity (the job then runs where the scheduler puts it)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    allowed = os.sched_getaffinity(0)
    spare = allowed - avoid
    return spare or allowed


def _kill(process: BaseProcess) -> None:
    """SIGKILL ``process`` and reap it. Its runner thread may be joining it too: whichever
    waitpid comes second gets ECHILD, which multiprocessing takes as "no status", and the
    runner ignores the status of a cancelled job."""
    with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
        process.kill()
        process.join(KILL_WAIT_S)

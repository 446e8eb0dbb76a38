"""The first code a job's process runs: tie its life to the server's, then lower its priority.

Standard library only, and the job's arguments arrive pickled as bytes, so that the
death signal is armed within milliseconds of the spawn, before numpy and the job's
modules load (seconds on a loaded machine, during which a dead server would otherwise
leave an orphan computing on).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import pickle
import signal
import threading
import time
from multiprocessing.connection import Connection

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_WATCH_S = 0.25  # a worker outlives a dead server by at most this (if the prctl is not there)


def die_with_parent(parent_pid: int) -> None:
    """SIGKILL this process when the server dies: the kernel's death signal, plus a parent watch.

    PR_SET_PDEATHSIG fires when the *thread* that started this process ends, so the server
    starts it from a thread that outlives it (the job's runner)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)

    def watch() -> None:
        while os.getppid() == parent_pid:  # after a death the orphan is re-parented (init, a subreaper)
            time.sleep(PARENT_WATCH_S)
        os.kill(os.getpid(), signal.SIGKILL)

    if os.getppid() != parent_pid:  # died before the prctl took hold
        os.kill(os.getpid(), signal.SIGKILL)
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


WORKER_NICE = 10  # added to the server's nice: a tenth of a nice-0 task's share


def lower_priority(cpus: set[int] | None = None) -> None:
    """nice 10 (a tenth of a nice-0 task's share) and SCHED_BATCH (never preempts an interactive
    task on wake-up): the API and the loop (SCHED_FIFO) always come first. ``cpus``: the CPUs to
    keep to (off the loop's, where the machine has one to spare; None = wherever).

    Not SCHED_IDLE: that runs only on an otherwise idle core, so on a busy machine a job
    would starve and never end (seen on a shared 2-core box at load 20)."""
    if cpus:
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setaffinity(0, cpus)
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICE)
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))


def main(conn: Connection, go: Connection, job: bytes, parent_pid: int, cpus: set[int] | None) -> None:
    """Spawn target: guard, wait for the server's go-ahead, then run the job (``pickle`` of the
    arguments of :func:`worker.main`).

    The go-ahead (``True`` on ``go``) comes once the server has seen the job still wanted after the
    spawn; ``False`` or a closed pipe (the job was cancelled while queued) ends the process before
    any of the job's work."""
    die_with_parent(parent_pid)
    lower_priority(cpus)
    try:
        wanted = bool(go.recv())
    except (EOFError, OSError):
        wanted = False
    go.close()
    if not wanted:
        conn.close()
        return
    from server.jobs import worker  # only now: numpy, scipy and the core load here

    worker.main(conn, *pickle.loads(job))

"""How the server starts its loop and seat processes, and how they tell that the server went away.

Under ``"forkserver"`` (the default) each process forks from one server-side interpreter that has
already imported what the loop needs (``LOOP_PRELOAD``), instead of a fresh interpreter importing
numpy, scipy and flexarm_core for every start (``"spawn"``). The forked child's parent is then the
fork server, not the server: the fork server exits when the server dies, so "my parent changed"
still means "the server went away", with the fork server's pid as the parent to watch.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
from multiprocessing import forkserver
from typing import Any

from server.rt import messages as m

START_METHODS = ("forkserver", "spawn")
#: imported once by the fork server: everything a loop or seat process imports (numpy, scipy.linalg,
#: scipy.optimize, flexarm_core), with a BLAS that a fork does not hang
LOOP_PRELOAD = ("server.rt.forkserver_preload",)


def loop_context(start_method: str = "forkserver") -> Any:
    """The multiprocessing context the loop and seat processes are started with."""
    if start_method not in START_METHODS:
        raise ValueError(f"start_method must be one of {', '.join(START_METHODS)}, not {start_method!r}")
    ctx = mp.get_context(start_method)
    if start_method == "forkserver":
        # takes effect when this process's fork server starts (its first start); a no-op later
        ctx.set_forkserver_preload(list(LOOP_PRELOAD))
    return ctx


def child_spec(ctx: Any, spec: m.LoopSpec) -> m.LoopSpec:
    """``spec`` for a child started through ``ctx``: its ``parent_pid`` the pid its parent has.

    Under spawn that is the server (``spec`` as it is); under forkserver the fork server, which exits
    with the server (once its children have let it go: :func:`let_fork_server_go`). A child that
    started after the fork server exited sees another parent at its first check and ends."""
    if ctx.get_start_method() != "forkserver":
        return spec
    forkserver.ensure_running()  # (re)starts it if it is not running: its pid is then known
    pid = getattr(forkserver._forkserver, "_forkserver_pid", None)  # no public handle on it
    if pid is None:
        raise RuntimeError("the fork server did not start: no pid to watch")
    return dataclasses.replace(spec, parent_pid=pid)


def let_fork_server_go() -> None:
    """Close this child's copy of the fork server's "alive" pipe, if it was started by one.

    multiprocessing hands each forked child that pipe's write end (so it could start children of its
    own through the fork server), and the fork server exits only once every copy is closed: kept, the
    fork server outlives a killed server for as long as this child lives, and this child, watching the
    fork server, never learns that the server went away. Loop and seat processes start no processes.
    """
    server = forkserver._forkserver  # multiprocessing's one per process; no public handle on the pipe
    if server.get_inherited_fds() is None:  # spawned, or this is the server itself: nothing to let go
        return
    fd = getattr(server, "_forkserver_alive_fd", None)
    if fd is not None:
        os.close(fd)
        setattr(server, "_forkserver_alive_fd", None)  # noqa: B010 (typeshed does not know it)

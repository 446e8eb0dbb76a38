"""A move that starts while omega0 is not identified restarts the identification on its first sample.

The one rule, for :class:`flexarm_core.run.controller.AdaptiveController` and the batch engine alike. When a
move is due (its first sample, :meth:`flexarm_core.control.trajectory.RestToRest.due`) it starts as scheduled;
where omega0 is not identified (an identification open or about to start, or the last one not accepted)
and the loop re-identifies on its own (``controller.adapt`` and ``estimator.auto_reidentify``), the
identification restarts on the move's first sample (reason ``move``, the paper's schedule: the move is
the excitation), so the window has all of it: restarted by the monitor halfway through, the softest
arms' windows did not settle, and at 5x noise their moves lost control. One due at this sample anyway,
or one that started at this very sample (the run's first), is kept.
"""

from __future__ import annotations

from flexarm_core.control.trajectory import RestToRest

OPEN = "an identification is open"


def unidentified(*, open_: bool, last_accepted: bool, last_verdict: str | None) -> str | None:
    """Why the omega0 in use is not an accepted identification's (None: it is); ``open_``: one runs or is due."""
    if open_:
        return OPEN
    return None if last_accepted else f"the last identification ended {last_verdict}"


def restarts(*, why: str | None, restart_pending: bool, started_now: bool) -> str | None:
    """The reason an identification restarts on a due move's first sample (``move``), or None: omega0 is
    identified (``why`` None, :func:`unidentified`), one is due to start at this sample anyway
    (``restart_pending``), or the open one started at this very sample (``started_now``)."""
    return None if why is None or restart_pending or started_now else "move"


def due_move(
    reference: RestToRest, t: float, *, reidentify: bool, running: bool, restart_pending: bool, opened: float,
    last_accepted: bool, last_verdict: str | None,
) -> str | None:  # fmt: skip
    """Start the move of ``reference`` due at ``t`` [s]; the reason an identification restarts now, or None
    (:func:`restart_at_move`'s, the controller's; a batch starts its shared reference's move once)."""
    reference.go()
    return restart_at_move(t, reidentify=reidentify, running=running, restart_pending=restart_pending,
                           opened=opened, last_accepted=last_accepted, last_verdict=last_verdict)  # fmt: skip


def restart_at_move(
    t: float, *, reidentify: bool, running: bool, restart_pending: bool, opened: float, last_accepted: bool,
    last_verdict: str | None,
) -> str | None:  # fmt: skip
    """The reason an identification restarts at a move due at ``t`` [s] (``move``), or None; the controller's
    and each batch member's, from what it knows.

    ``reidentify``: the loop adapts and re-identifies on its own (else nothing restarts); ``running``: an
    identification is open; ``restart_pending``: one is due to start at this sample anyway; ``opened`` [s]:
    the start of the latest identification, accepted (``last_accepted``) or not (``last_verdict``).
    """
    if not reidentify:
        return None
    why = unidentified(open_=restart_pending or running, last_accepted=last_accepted, last_verdict=last_verdict)
    return restarts(why=why, restart_pending=restart_pending, started_now=running and opened >= t - 1e-9)

"""Whether a due move starts, waits for a probe or rests (``trajectory.hold_probe`` > 0, issue 13).

The one rule, for :class:`flexarm_core.run.controller.AdaptiveController` and the batch engine alike.
When a move is due (its first sample, :meth:`flexarm_core.control.trajectory.RestToRest.due`):

- omega0 not identified (an identification open or about to start, or the last one not accepted):
  hold the move for a probe (the identification restarts on it), unless ``hold_max`` probes since
  the last accepted identification have not given one (a probe too small for this arm: a stiff
  link deflects little, a soft one's estimate does not settle on it); then the move starts with
  the omega0 in use, and so do the later ones until an identification is accepted, so a run is
  never delayed by more than ``hold_max`` holds in a row. Such a move restarts the identification
  on its first sample (reason ``move``, the paper's schedule: the move is the excitation), so the
  window has all of it: restarted by the monitor halfway through, the softest arms' windows did
  not settle, and at 5x noise their moves lost control (:func:`restarts`);
- identified, but retuned less than ``probe_rest`` ago: rest until then (the retune's transient
  decays first: triple outer pole at -a, 0.85 s to 2 % at a = 10 rad/s);
- else the move starts.
"""

from __future__ import annotations

from typing import Any, Literal

from flexarm_core.config.params import TrajectoryParams
from flexarm_core.control.trajectory import RestToRest

OPEN = "an identification is open"
SETTLES = "the last retune settles"

Action = Literal["go", "probe", "rest"]


def unidentified(*, open_: bool, last_accepted: bool, last_verdict: str | None) -> str | None:
    """Why the omega0 in use is not an accepted identification's (None: it is); ``open_``: one runs or is due."""
    if open_:
        return OPEN
    return None if last_accepted else f"the last identification ended {last_verdict}"


def decide(
    *, why: str | None, t: float, t_retuned: float, probe_rest: float, probes: int, hold_max: int
) -> tuple[Action, float]:
    """(what the due move does at ``t`` [s], the rest's length [s] for "rest", else 0).

    ``why``: :func:`unidentified`'s answer; ``t_retuned`` [s]: the last omega0 update; ``probes``: holds for a
    probe since the last accepted identification.
    """
    if why is not None:
        return ("probe", 0.0) if probes < hold_max else ("go", 0.0)
    settling = t_retuned + probe_rest - t
    return ("rest", settling) if settling > 1e-9 else ("go", 0.0)


def restarts(action: Action, why: str | None) -> str | None:
    """The reason an identification restarts on the due move's first sample: ``hold`` for a probe, ``move``
    for a move that starts while omega0 is not identified; None: none restarts."""
    if action == "probe":
        return "hold"
    return "move" if action == "go" and why is not None else None


def due_move(
    reference: RestToRest, t: float, *, adapt: bool, running: bool, restart_pending: bool, opened: float,
    last_accepted: bool, last_verdict: str | None, t_retuned: float, probes: int, params: TrajectoryParams,
) -> tuple[int, dict[str, Any] | None, str | None]:  # fmt: skip
    """The move of ``reference`` due at ``t`` [s]: the controller's and each batch member's, from what it knows.

    ``adapt``: without adaptation an estimate is never used, so the move starts (no hold); ``running``: an
    identification is open; ``restart_pending``: one is due to start at this sample anyway; ``opened`` [s]:
    the start of the latest identification, accepted (``last_accepted``) or not (``last_verdict``). Returns
    :func:`gate`'s (probes, event or None, the reason an identification restarts now or None).
    """
    if not adapt:
        reference.go()
        return probes, None, None
    why = unidentified(open_=restart_pending or running, last_accepted=last_accepted, last_verdict=last_verdict)
    return gate(reference, t, why=why, t_retuned=t_retuned, probes=probes, params=params,
                restart_pending=restart_pending, started_now=running and opened >= t - 1e-9)  # fmt: skip


def gate(
    reference: RestToRest, t: float, *, why: str | None, t_retuned: float, probes: int, params: TrajectoryParams,
    restart_pending: bool, started_now: bool,
) -> tuple[int, dict[str, Any] | None, str | None]:  # fmt: skip
    """The due move of ``reference`` at ``t`` [s], for the controller and for each member of a batch alike.

    ``why``: :func:`unidentified`'s answer; ``t_retuned`` [s]: the last omega0 update; ``probes``: holds
    for a probe since the last accepted identification; ``restart_pending``: an identification is due
    to start at this sample anyway; ``started_now``: the open one started at this very sample (the
    run's first: it is kept). Returns (the probes counting this one, the event to log or None, the
    reason an identification restarts now or None).
    """
    action, rest = decide(why=why, t=t, t_retuned=t_retuned, probe_rest=params.probe_rest, probes=probes,
                          hold_max=params.hold_max)  # fmt: skip
    probes += action == "probe"
    event = act(reference, t, action, why=why, rest=rest, probes=probes, hold_probe=params.hold_probe)
    reason = restarts(action, why)
    return probes, event, (None if restart_pending or started_now else reason)


def act(
    reference: RestToRest, t: float, action: Action, *, why: str | None, rest: float, probes: int, hold_probe: float
) -> dict[str, Any] | None:
    """Carry out :func:`decide`'s ``action`` for the due move of ``reference`` at ``t`` [s]; the event to log.

    ``probes``: the probe holds so far (counting this one, for a probe). None: the move starts identified.
    """
    i = reference.next_move
    if action == "go":
        reference.go()
        return None if why is None else {"t": t, "type": "move_unidentified", "move": i, "reason": why,
                                         "holds": probes}  # fmt: skip
    if action == "rest":
        hold = reference.hold(t, 0.0, length=rest)
        return {"t": t, "type": "move_held", **hold.as_dict(), "reason": SETTLES}
    hold = reference.hold(t, hold_probe)
    return {"t": t, "type": "move_held", **hold.as_dict(), "reason": why}

"""The identification sequencing, one definition for one run (floats) and a batch of B members ((B,) arrays).

Per sample: a restart asked for before this sample (the residual monitor fired, a command, the move gate, a
failed identification after provisional retunes) starts a new identification, closing the open one as
``restarted``; the estimator takes the sample (its link filter on every sample); an identification that ended
is finished (the monitor rearmed; accepted: the omega0 in use replaced, an ``omega0_update`` event; failed: the
reason recorded); then the residual monitor takes the sample, judging the members whose identification is over
(automatic re-identification), and a firing asks for a restart at the next sample (this one is taken).

The controller (:class:`flexarm_core.run.controller.AdaptiveController`) drives it with floats and retunes at an
acceptance; the batch engine (:mod:`flexarm_core.batch.loop`) with masks and (B,) arrays. The records
(:class:`Identification` and the events, per member) are built only when something happens, one member at a
time, so the per-sample cost is the estimator's and the monitor's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flexarm_core.events import Event, IdentificationFailed, IdentificationStart, Omega0Update
from flexarm_core.identify.acceptance import Verdict
from flexarm_core.identify.estimator import Omega0Estimator
from flexarm_core.identify.monitor import ResidualMonitor, mismatch_event
from flexarm_core.lanes import any_of, at, members, put


@dataclass
class Identification:
    """One identification: started at ``t_start`` [s] because of ``reason``."""

    t_start: float
    reason: str
    t_update: float | None = None
    omega0_estimate: float | None = None
    accepted: bool = False
    failure: str | None = None  # why no estimate was accepted (insufficient excitation, ...)
    verdict: str | None = None  # how it ended: a supervisor.Verdict name in lower case; None while open

    def as_dict(self) -> dict[str, Any]:
        return {
            "t_start": self.t_start,
            "reason": self.reason,
            "t_update": self.t_update,
            "omega0_estimate": self.omega0_estimate,
            "accepted": self.accepted,
            "failure": self.failure,
            "verdict": self.verdict,
        }


class IdentificationSequence:
    """Start, finish and restart of the identifications of one run (``size`` None) or of B members.

    Parameters
    ----------
    estimator : Omega0Estimator
        The run's (or the batch's, ``size`` B), already restarted at 0 with the omega0 in use.
    monitor : ResidualMonitor
        The residual monitor on the estimator's running fit (``recent``).
    size : int or None
        None for one run; B for a batch.
    replan_window : ReplanWindow or None
        The re-plan's window (:class:`flexarm_core.control.replan.ReplanWindow`): a member whose identification
        ends failed
        after provisional retunes in it restarts at once (reason ``provisional``); None: no provisional retunes.

    State: ``restart`` (bool, or (B,) mask) a restart is due at the next sample, ``restart_reason`` the reason of
    a member's (member index -> reason; ``residual`` where none), ``started`` the members that started at the
    latest sample, ``identifications`` and ``events`` one list per member.
    """

    def __init__(self, estimator: Omega0Estimator, monitor: ResidualMonitor, *, size: int | None,
                 replan_window: Any = None) -> None:  # fmt: skip
        self.estimator, self.monitor, self.replan_window = estimator, monitor, replan_window
        n = 1 if size is None else size
        self.identifications: list[list[Identification]] = [[Identification(0.0, "start")] for _ in range(n)]
        self.events: list[list[Event]] = [[] for _ in range(n)]
        self.restart: Any = estimator.running & False
        self.restart_reason: dict[int, str] = {}
        self.started: Any = self.restart

    def ask(self, member: int, reason: str) -> None:
        """A restart of ``member``'s identification (0 for one run) at the next sample, because of ``reason``."""
        self.restart = put(self.restart, member, True)
        self.restart_reason[member] = reason

    def step(self, t: float, theta_m: Any, gamma: Any, omega0: Any, adapt: Any, auto: Any) -> tuple[Any, Any, Any]:
        """Take sample ``t`` [s] (``theta_m`` [rad], ``gamma`` [N m]) with ``omega0`` [rad/s] in use.

        ``adapt``: an accepted estimate replaces the omega0 in use; ``auto``: the monitor may restart the
        identification. Returns (the members that were identifying, those whose estimate was accepted now: False
        where none was, the omega0 in use: the accepted estimate there; a batch's array is updated in place). Positional
        arguments (every period calls it).
        """
        est = self.estimator
        started = self.started = self.restart
        if started if started.__class__ is bool else started.any():
            self._start(t, started, omega0, adapt)
        running = est.running
        ended = est.update(t, theta_m, gamma)  # every sample: its link filter also feeds the monitor
        accepted: Any = False  # (or a mask, where any ended)
        if ended if ended.__class__ is bool else ended.any():
            accepted, omega0 = self._finish(ended, t, omega0, adapt)
        m = self.monitor
        fired = m.update(omega0, auto & ((est.running | ended) ^ True))  # est.recent took this sample
        if fired if fired.__class__ is bool else fired.any():
            for b in members(fired):
                self.events[b].append(mismatch_event(t, at(m.mismatch, b), at(m.significance, b)))
            self.restart = self.restart | fired  # the next sample starts the window (this one is taken)
        return running, accepted, omega0

    def close(self, t: float, omega0: Any, adapt: Any) -> None:
        """The end of the run at ``t`` [s]: an identification still open ends failed (``run_ended``)."""
        open_ = self.estimator.close(t, Verdict.RUN_ENDED)
        if any_of(open_):
            self._finish(open_, t, omega0, adapt)

    def _start(self, t: float, mask: Any, omega0: Any, adapt: Any) -> None:
        est = self.estimator
        was = est.close(t, Verdict.RESTARTED, mask)  # a restart while identifying: the open one ends, not vanishes
        if any_of(was):
            self._finish(was, t, omega0, adapt)
        est.restart(t, omega0_in_use=omega0, members=mask)
        reasons = self.restart_reason
        for b in members(mask):
            reason = reasons.get(b, "residual")
            self.identifications[b].append(Identification(t_start=t, reason=reason))
            self.events[b].append(IdentificationStart(t, reason=reason))
        reasons.clear()  # (a restart asked by a closure here is dropped with it: this sample starts one)
        self.restart = self.restart & False

    def _finish(self, ended: Any, t: float, omega0: Any, adapt: Any) -> tuple[Any, Any]:
        """The identifications of the ``ended`` members end at ``t`` [s]; returns (accepted, omega0 in use)."""
        est = self.estimator
        self.monitor.rearm(ended)
        frozen = ended & est.accepted
        window = self.replan_window
        provisional = window is not None and window.provisional_in_window > 0
        for b in members(ended):
            ident, events = self.identifications[b][-1], self.events[b]
            ident.t_update = t
            ident.verdict = Verdict(int(at(est.verdict, b))).name.lower()
            if at(frozen, b):
                w = at(est.frozen_value, b)
                ident.omega0_estimate = w
                ident.accepted = bool(at(adapt, b))
                if ident.accepted:
                    omega0 = put(omega0, b, w)
                    events.append(Omega0Update(t, omega0=w, reason=ident.reason))
            else:
                ident.failure = est.failure if est.size is None else est.reason(b)
                events.append(IdentificationFailed(t, reason=ident.failure))
                if at(provisional, b):
                    # the omega0 in use is this window's own, not vetted; close to the truth, the monitor would
                    # not fire: the identification restarts at once (replan.py)
                    self.ask(b, "provisional")
        return frozen & adapt, omega0

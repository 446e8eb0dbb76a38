"""The events a run logs (the summary's ``events``, docs/records.md): one frozen dataclass per kind.

Each kind's ``to_dict()`` is the record's form, ``{"t": t, "type": type, <fields in order>}``, the dict the
summary, the record's JSON, the exports, the API and the dashboard read; :func:`event_from_dict` reads it
back. It lives beside ``lanes.py``, below every layer, because identify/, supervise/, run/ and batch/ all
build events and the exports take their schemas from :data:`EVENT_TYPES`: a new kind is declared once.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar


@dataclass(frozen=True, slots=True)
class Event:
    """An event at ``t`` [s] of run time; each kind names its ``type`` and adds its fields."""

    type: ClassVar[str]
    t: float

    def to_dict(self) -> dict[str, Any]:
        """``{"t": t, "type": type, <each field in declaration order>}``: the record's form."""
        out: dict[str, Any] = {"t": self.t, "type": self.type}
        names: tuple[str, ...] = self.__match_args__  # the fields, t first
        for name in names[1:]:
            out[name] = getattr(self, name)
        return out


@dataclass(frozen=True, slots=True)
class IdentificationStart(Event):
    """An identification window opened at ``t`` [s].

    ``reason``: ``start`` (the first, at t = 0), ``residual``, ``command``, ``move`` or ``provisional``.
    """

    type: ClassVar[str] = "identification_start"
    reason: str


@dataclass(frozen=True, slots=True)
class IdentificationFailed(Event):
    """An identification window ended at ``t`` [s] without an accepted estimate.

    ``reason``: why, in words (:func:`flexarm_core.identify.acceptance.explain`); None where the estimator
    gave none (its ``failure`` is typed so, though a failed window always words its reason).
    """

    type: ClassVar[str] = "identification_failed"
    reason: str | None


@dataclass(frozen=True, slots=True)
class Omega0Update(Event):
    """The controller was retuned at ``t`` [s] to a new omega0.

    ``omega0`` [rad/s]: in use from this sample on; ``reason``: the accepted identification's, or
    ``loss_of_control`` (the last good omega0) or a command's.
    """

    type: ClassVar[str] = "omega0_update"
    omega0: float
    reason: str


@dataclass(frozen=True, slots=True)
class Omega0Provisional(Event):
    """The controller was retuned at ``t`` [s] to the running estimate, not yet accepted.

    ``omega0`` [rad/s]: the estimate, in use from this sample on; ``reason``: ``provisional``.
    """

    type: ClassVar[str] = "omega0_provisional"
    omega0: float
    reason: str = "provisional"


@dataclass(frozen=True, slots=True)
class ResidualMismatch(Event):
    """The residual monitor fired at ``t`` [s]: the omega0 in use no longer fits the link equation.

    ``ratio`` [1]: the mismatch ``w_fit^2 / omega0^2 - 1``; ``significance`` [1]: ``|w_fit^2 - omega0^2|``
    in standard errors of the running fit (both at the sample that fired).
    """

    type: ClassVar[str] = "residual_mismatch"
    ratio: float
    significance: float


@dataclass(frozen=True, slots=True)
class PayloadChange(Event):
    """The tip mass changed at ``t`` [s] (simulated arm).

    ``tip_mass`` [kg]: the new one; ``reason``: ``command`` or ``scheduled``.
    """

    type: ClassVar[str] = "payload_change"
    tip_mass: float
    reason: str


@dataclass(frozen=True, slots=True)
class EmergencyStop(Event):
    """The amplifier was set to 0 V at ``t`` [s] by an emergency stop."""

    type: ClassVar[str] = "emergency_stop"


@dataclass(frozen=True, slots=True)
class ParamChange(Event):
    """Parameters changed at ``t`` [s] during the run.

    ``changes``: dotted key -> new value, in the key's unit (docs/parameters.md); ``reason``: the
    parameter log's (``command``), None where it gave none.
    """

    type: ClassVar[str] = "param_change"
    changes: dict[str, Any]
    reason: str | None


@dataclass(frozen=True, slots=True)
class LossOfControl(Event):
    """The divergence detector fired at ``t`` [s].

    ``trigger``: ``tracking`` or ``saturation``; ``reason``: what it saw, ``response``: what the loop did
    (in words); over the detector's window, ``tip_error_rms`` [rad] and ``saturated_fraction`` [1].
    """

    type: ClassVar[str] = "loss_of_control"
    trigger: str
    reason: str
    response: str
    tip_error_rms: float
    saturated_fraction: float


@dataclass(frozen=True, slots=True)
class ControlRecovered(Event):
    """The loop came back within the divergence bounds at ``t`` [s]."""

    type: ClassVar[str] = "control_recovered"


@dataclass(frozen=True, slots=True)
class RunEnd(Event):
    """How the run ended, at ``t`` [s].

    ``status``: the record's (a fault ends a run with ``fault``); ``fault_reason``: why, else None.
    """

    type: ClassVar[str] = "run_end"
    status: str
    fault_reason: str | None


#: type -> its dataclass, in the order the exports' schema lists them
KINDS: Mapping[str, type[Event]] = {
    kind.type: kind
    for kind in (IdentificationStart, IdentificationFailed, Omega0Update, Omega0Provisional, ResidualMismatch,
                 PayloadChange, EmergencyStop, ParamChange, LossOfControl, ControlRecovered, RunEnd)
}  # fmt: skip

#: type -> what it means, the first line of its docstring (the fields: the dataclass, docs/records.md "Events")
EVENT_TYPES: Mapping[str, str] = {name: (kind.__doc__ or "").split("\n")[0] for name, kind in KINDS.items()}


def event_from_dict(record: Mapping[str, Any]) -> Event:
    """The event a record's dict (``to_dict``'s form) holds; ValueError naming an unknown type or a wrong field."""
    name = record.get("type")
    kind = KINDS.get(name) if isinstance(name, str) else None
    if kind is None:
        raise ValueError(f"unknown event type {name!r}: one of {', '.join(KINDS)}")
    names = kind.__match_args__
    missing = [n for n in names if n not in record]
    extra = [k for k in record if k != "type" and k not in names]
    if missing or extra:
        raise ValueError(f"a {kind.type} event has the fields {', '.join(names)}: "
                         f"missing {missing or 'none'}, unexpected {extra or 'none'}")  # fmt: skip
    return kind(**{n: record[n] for n in names})

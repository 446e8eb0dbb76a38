"""The kinds of event a run logs (the summary's ``events``, docs/records.md), in one place.

Every event is a dict with ``t`` [s] and ``type``, one of :data:`EVENT_TYPES`; the exports take
their schemas from here, so a new kind of event is declared once.
"""

from __future__ import annotations

#: type -> what it means (the fields of each: docs/records.md "Events")
EVENT_TYPES: dict[str, str] = {
    "identification_start": "an identification window opened (reason: start, residual, command, move, provisional)",
    "identification_failed": "a window ended without an accepted estimate (reason)",
    "omega0_update": "the controller was retuned to a new omega0",
    "omega0_provisional": "the controller was retuned to the running estimate, not yet accepted (omega0)",
    "residual_mismatch": "the residual monitor fired (ratio)",
    "payload_change": "the tip mass changed (simulated arm)",
    "emergency_stop": "the amplifier was set to 0 V by an emergency stop",
    "param_change": "parameters changed during the run",
    "loss_of_control": "the divergence detector fired (trigger, reason, response)",
    "control_recovered": "the loop came back within the divergence bounds",
    "run_end": "how the run ended (status, fault_reason)",
}

"""The payload-change scenario as it was before its holds (``trajectory.hold_probe``, issue 13).

Moves at 0, 1.5, 3 and 4.5 s and the change at 2.2 s, during the second: for the tests of other
mechanisms written against that timing, and for the batch engine, which refuses holds.
"""

from __future__ import annotations

from flexarm_core import Config, apply_overrides, scenario_config

UNHELD: dict[str, object] = {"trajectory.hold_probe": 0.0, "payload.change_time": 2.2, "run.duration": 6.0}


def payload_unheld(overrides: dict[str, object] | None = None) -> Config:
    """The scenario without holds, with ``overrides`` on top."""
    return apply_overrides(scenario_config("payload-change"), {**UNHELD, **(overrides or {})})

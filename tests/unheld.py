"""The payload-change scenario with its change at 2.2 s, during the second move (moves at 0, 1.5, 3 and 4.5 s),
on the nominal reference (no re-plan, no provisional retune): for the tests of other mechanisms written against
that timing and that loop."""

from __future__ import annotations

from flexarm_core import Config, apply_overrides, scenario_config

UNHELD: dict[str, object] = {"payload.change_time": 2.2, "run.duration": 6.0, "controller.replan": False,
                             "controller.provisional_start": 0.0}


def payload_unheld(overrides: dict[str, object] | None = None) -> Config:
    """The scenario with the change at 2.2 s on the nominal reference, with ``overrides`` on top."""
    return apply_overrides(scenario_config("payload-change"), {**UNHELD, **(overrides or {})})

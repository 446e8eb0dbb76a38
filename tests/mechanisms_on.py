"""The paper's experiment with the product's mechanisms back on, for tests of those mechanisms.

The paper presets (``paper-exp1``, ``paper-exp2``, ``fixed-omega0``) turn every mechanism beyond the
paper off (:data:`flexarm_core.config.scenarios.PAPER_MECHANISMS_OFF`); a test of the acceptance, the
residual monitor, the loss-of-control response, anti-windup or the bumpless retune on the paper's
arm and schedule applies :data:`MECHANISMS_ON` (each of those keys at its default) on top.
"""

from __future__ import annotations

from flexarm_core import Config, apply_overrides, scenario_config
from flexarm_core.config.params import config_to_flat
from flexarm_core.config.scenarios import PAPER_MECHANISMS_OFF

_DEFAULTS = config_to_flat(Config())
MECHANISMS_ON: dict[str, object] = {key: _DEFAULTS[key] for key in PAPER_MECHANISMS_OFF}


def with_mechanisms(name: str) -> Config:
    """Scenario ``name``'s config with :data:`MECHANISMS_ON` applied (the paper's arm and schedule, the product's
    mechanisms)."""
    return apply_overrides(scenario_config(name), MECHANISMS_ON)

"""flexarm_core: the flexible arm, the algebraic omega0 estimator and the adaptive two-stage GPI.

numpy/scipy only. See docs/ARCHITECTURE.md for how the server and the
dashboard use it.
"""

from flexarm_core.backend import Backend, Measurement, SimulatedArm
from flexarm_core.configure import apply_overrides, config_from_nested
from flexarm_core.controller import AdaptiveController, StepSignals
from flexarm_core.params import (
    PARAM_SPECS,
    Config,
    ParamError,
    ParamSpec,
    config_to_flat,
    config_to_nested,
    omega0_from_tip_mass,
    tip_mass_from_omega0,
)
from flexarm_core.record import COLUMNS
from flexarm_core.scenarios import SCENARIOS, Scenario, scenario_config
from flexarm_core.session import RunResult, RunSession
from flexarm_core.simulator import simulate

__all__ = [
    "COLUMNS",
    "PARAM_SPECS",
    "SCENARIOS",
    "AdaptiveController",
    "Backend",
    "Config",
    "Measurement",
    "ParamError",
    "ParamSpec",
    "RunResult",
    "RunSession",
    "Scenario",
    "SimulatedArm",
    "StepSignals",
    "apply_overrides",
    "config_from_nested",
    "config_to_flat",
    "config_to_nested",
    "omega0_from_tip_mass",
    "scenario_config",
    "simulate",
    "tip_mass_from_omega0",
]

"""flexarm_core: the flexible arm, the algebraic omega0 estimator and the adaptive two-stage GPI.

numpy/scipy only. See docs/ARCHITECTURE.md for how the server and the
dashboard use it.

The names below are imported from their modules when first used (``from flexarm_core import
simulate`` imports the run and everything it needs; ``from flexarm_core.params import PARAM_SPECS``
only the parameter definitions): so ``flexarm --help`` lists the parameters without importing
numpy and scipy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flexarm_core.backend import Backend, Measurement, SimulatedArm
    from flexarm_core.configure import apply_overrides, config_from_nested, scenario_config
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
    from flexarm_core.scenarios import SCENARIOS, Scenario
    from flexarm_core.session import RunResult, RunSession
    from flexarm_core.simulator import simulate

#: each public name and the module that defines it (the imports above, for type checkers)
_HOME = {
    "Backend": "backend", "Measurement": "backend", "SimulatedArm": "backend",
    "apply_overrides": "configure", "config_from_nested": "configure", "scenario_config": "configure",
    "AdaptiveController": "controller", "StepSignals": "controller",
    "PARAM_SPECS": "params", "Config": "params", "ParamError": "params", "ParamSpec": "params",
    "config_to_flat": "params", "config_to_nested": "params", "omega0_from_tip_mass": "params",
    "tip_mass_from_omega0": "params",
    "COLUMNS": "record",
    "SCENARIOS": "scenarios", "Scenario": "scenarios",
    "RunResult": "session", "RunSession": "session",
    "simulate": "simulator",
}  # fmt: skip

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


if not TYPE_CHECKING:  # type checkers read the imports above (and flag a name not among them)

    def __getattr__(name: str) -> Any:
        home = _HOME.get(name)
        if home is None:
            raise AttributeError(f"module 'flexarm_core' has no attribute {name!r}")
        return getattr(importlib.import_module(f"flexarm_core.{home}"), name)

    def __dir__() -> list[str]:
        return sorted({*globals(), *_HOME})

"""flexarm_core: the flexible arm, the algebraic omega0 estimator and the adaptive two-stage GPI.

numpy/scipy only. See docs/ARCHITECTURE.md for how the server and the
dashboard use it.

The names below are imported from their modules when first used (``from flexarm_core import
simulate`` imports the run and everything it needs; ``from flexarm_core.config.params import PARAM_SPECS``
only the parameter definitions): so ``flexarm --help`` lists the parameters without importing
numpy and scipy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flexarm_core.arm.backend import Backend, Measurement, SimulatedArm
    from flexarm_core.config.params import (
        PARAM_SPECS,
        Config,
        ParamError,
        ParamSpec,
        config_to_flat,
        config_to_nested,
        omega0_from_tip_mass,
        tip_mass_from_omega0,
    )
    from flexarm_core.config.scenarios import SCENARIOS, Scenario
    from flexarm_core.run.configure import apply_overrides, config_from_nested, scenario_config
    from flexarm_core.run.controller import AdaptiveController, StepSignals
    from flexarm_core.run.record import COLUMNS
    from flexarm_core.run.session import RunResult, RunSession
    from flexarm_core.run.simulator import simulate

#: each public name and the module that defines it (the imports above, for type checkers)
_HOME = {
    "Backend": "arm.backend", "Measurement": "arm.backend", "SimulatedArm": "arm.backend",
    "apply_overrides": "run.configure", "config_from_nested": "run.configure",
    "scenario_config": "run.configure",
    "AdaptiveController": "run.controller", "StepSignals": "run.controller",
    "PARAM_SPECS": "config.params", "Config": "config.params", "ParamError": "config.params",
    "ParamSpec": "config.params",
    "config_to_flat": "config.params", "config_to_nested": "config.params", "omega0_from_tip_mass": "config.params",
    "tip_mass_from_omega0": "config.params",
    "COLUMNS": "run.record",
    "SCENARIOS": "config.scenarios", "Scenario": "config.scenarios",
    "RunResult": "run.session", "RunSession": "run.session",
    "simulate": "run.simulator",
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

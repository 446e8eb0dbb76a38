"""Every tunable of a run, with its unit and valid range, in one place.

The CLI's ``--set KEY=VALUE``, the REST API's nested JSON and the dashboard's
sliders all read :data:`PARAM_SPECS`, so a range is written once. The groups'
fields are declared in :mod:`flexarm_core.config.param_groups` (defaults: the paper's
Table I and Sec. IV where it gives one), what a parameter is in
:mod:`flexarm_core.config.param_spec`; this module holds the whole :class:`Config` and
how it changes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from flexarm_core.config.param_groups import (
    ControllerParams,
    DivergenceParams,
    EstimatorParams,
    PayloadParams,
    PlantParams,
    RunParams,
    SensorParams,
    TrajectoryParams,
    omega0_from_tip_mass,
    tip_mass_from_omega0,
)
from flexarm_core.config.param_spec import ParamError, ParamKind, ParamSpec

__all__ = [
    "PARAM_SPECS",
    "REMOVED_KEYS",
    "Config",
    "ControllerParams",
    "DivergenceParams",
    "EstimatorParams",
    "ParamError",
    "ParamKind",
    "ParamSpec",
    "PayloadParams",
    "PlantParams",
    "RunParams",
    "SensorParams",
    "TrajectoryParams",
    "config_to_flat",
    "config_to_nested",
    "flatten",
    "omega0_from_tip_mass",
    "override_values",
    "tip_mass_from_omega0",
]

_HOLDS = "the held moves were removed: every move starts on its schedule, re-planned from the arm's state"
_PROBE = "the identification probe was removed: the first move is the excitation"
#: keys of earlier versions, removed with the mechanism they set, and why: a saved record may still name them
REMOVED_KEYS: Mapping[str, str] = MappingProxyType({
    "trajectory.hold_probe": _HOLDS,
    "trajectory.hold_max": _HOLDS,
    **{f"trajectory.probe_{k}": _PROBE for k in ("amplitude", "time", "rest", "listen", "per_noise", "amplitude_max")},
    "controller.first_tuning": "the safe first tuning was removed: the first controller is tuned with the guess",
})


@dataclass(frozen=True)
class Config:
    """A whole run's parameters; immutable, changed only through :func:`apply_overrides`."""

    plant: PlantParams = field(default_factory=PlantParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    trajectory: TrajectoryParams = field(default_factory=TrajectoryParams)
    run: RunParams = field(default_factory=RunParams)
    payload: PayloadParams = field(default_factory=PayloadParams)
    divergence: DivergenceParams = field(default_factory=DivergenceParams)


def _build_specs() -> dict[str, ParamSpec]:
    specs: dict[str, ParamSpec] = {}
    for group in dataclasses.fields(Config):
        group_type = group.default_factory
        for f in dataclasses.fields(group_type):  # type: ignore[arg-type]
            md = f.metadata
            if md.get("choices"):
                kind: ParamKind = "choice"
            elif isinstance(f.default, bool):
                kind = "bool"
            elif isinstance(f.default, int) and not isinstance(f.default, bool):
                kind = "int"
            else:
                kind = "float"
            key = f"{group.name}.{f.name}"
            specs[key] = ParamSpec(
                key=key,
                kind=kind,
                unit=md["unit"],
                low=md["low"],
                high=md["high"],
                doc=md["doc"],
                choices=tuple(md.get("choices", ())),
                optional=bool(md.get("optional", False)),
                detail=str(md.get("detail", "")),
            )
    return specs


#: read-only: a parameter, its range and its choices are its definition's in param_groups.py, nothing else's
PARAM_SPECS: Mapping[str, ParamSpec] = MappingProxyType(_build_specs())


def _check_pole_order(config: Config) -> None:
    inner, outer = config.controller.inner_pole, config.controller.outer_pole
    if inner <= outer:
        spec = PARAM_SPECS["controller.inner_pole"]
        raise ParamError(
            "controller.inner_pole",
            f"{inner:g} rad/s must be faster than controller.outer_pole ({outer:g} rad/s); allowed above"
            f" {outer:g} rad/s (up to {spec.high:g}), or a slower controller.outer_pole",
        )


def override_values(config: Config, overrides: Mapping[str, object]) -> Config:
    """Return ``config`` with dotted-key overrides applied, all or nothing: each key's range and the pole
    order checked, not whether the loop can run (:func:`flexarm_core.run.configure.apply_overrides` checks both).

    Raises :class:`ParamError` naming the first bad key and its allowed range.
    """
    changes: dict[str, dict[str, Any]] = {}
    for key, raw in overrides.items():
        spec = PARAM_SPECS.get(key)
        if spec is None and key in REMOVED_KEYS:
            raise ParamError(key, f"no longer a parameter ({REMOVED_KEYS[key]}); a record that names it was made by"
                             " an earlier version")
        if spec is None:
            raise ParamError(key, "unknown parameter; known keys: " + ", ".join(sorted(PARAM_SPECS)))
        group, name = key.split(".", 1)
        changes.setdefault(group, {})[name] = spec.parse(raw)
    updated = dataclasses.replace(
        config,
        **{g: dataclasses.replace(getattr(config, g), **kv) for g, kv in changes.items()},
    )
    _check_pole_order(updated)
    return updated


def flatten(nested: Mapping[str, object]) -> dict[str, object]:
    """``{"plant": {"tip_mass": 0.03}}`` -> ``{"plant.tip_mass": 0.03}``; rejects bad shapes."""
    flat: dict[str, object] = {}
    for group, values in nested.items():
        if not isinstance(values, Mapping):
            raise ParamError(str(group), 'expected an object of parameters, e.g. {"plant": {"tip_mass": 0.03}}')
        for name, value in values.items():
            flat[f"{group}.{name}"] = value
    return flat


def config_to_nested(config: Config) -> dict[str, dict[str, Any]]:
    """The nested-JSON form of a config (same keys as ``--set``)."""
    return {g.name: dataclasses.asdict(getattr(config, g.name)) for g in dataclasses.fields(Config)}


def config_to_flat(config: Config) -> dict[str, Any]:
    return flatten(config_to_nested(config))

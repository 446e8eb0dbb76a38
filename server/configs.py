"""Building a run's :class:`~flexarm_core.Config` from a request, with errors that name the field."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from flexarm_core import PARAM_SPECS, Config, ParamError, apply_overrides, scenario_config
from flexarm_core.config.params import flatten


def build_config(
    base: Config,
    *,
    scenario: str | None = None,
    params: Mapping[str, Any] | None = None,
    duration_s: float | None = None,
) -> Config:
    """``base`` (or the scenario's preset on top of the defaults), then nested ``params``, then duration.

    Raises :class:`ParamError` naming the key and its allowed range; an unknown
    scenario is reported as a ``ParamError`` on the key ``scenario``.
    """
    config = base
    if scenario is not None:
        try:
            # the scenario's preset on top of the defaults, keeping the server's sample time
            config = scenario_config(scenario, Config(run=dataclasses.replace(Config().run,
                                                                          sample_time=base.run.sample_time)))
        except KeyError as exc:
            raise ParamError("scenario", str(exc.args[0])) from None
    overrides: dict[str, object] = flatten(params or {})
    if duration_s is not None:
        overrides["run.duration"] = duration_s
    return apply_overrides(config, overrides)


def describe(key: str) -> str:
    """``"plant.tip_mass: [0.001, 1] kg"`` for an error message; unknown keys pass through."""
    spec = PARAM_SPECS.get(key)
    return f"{key}: {spec.describe_range()}" if spec else key

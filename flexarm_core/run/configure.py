"""A configuration changed by dotted keys and checked whole: each key's range, then whether the loop can run.

:func:`flexarm_core.config.params.override_values` parses the keys and checks their ranges and the
pole order; :func:`apply_overrides` adds :func:`flexarm_core.run.feasibility.check_feasible`, which
builds the discrete loops. It lives above :mod:`flexarm_core.config.params` because those loops' modules
import params. Every path that builds a config (the CLI, the REST API, the dashboard,
experiments, sweeps, mid-run changes) goes through :func:`apply_overrides`; a named scenario's
through :func:`scenario_config`.
"""

from __future__ import annotations

from collections.abc import Mapping

from flexarm_core.config.params import Config, flatten, override_values
from flexarm_core.config.scenarios import SCENARIOS
from flexarm_core.run.feasibility import check_feasible


def apply_overrides(config: Config, overrides: Mapping[str, object]) -> Config:
    """Return ``config`` with dotted-key overrides applied, all or nothing.

    Raises :class:`~flexarm_core.config.params.ParamError` naming the first bad key and its allowed range,
    or the parameters of a combination that cannot run (:mod:`flexarm_core.run.feasibility`). ``config`` is
    taken as checked (the defaults, or a config this built): the costly checks run where the overrides
    change their inputs.
    """
    updated = override_values(config, overrides)
    check_feasible(updated, checked=config)  # what the overrides leave as in ``config`` is not checked again
    return updated


def config_from_nested(nested: Mapping[str, object], base: Config | None = None) -> Config:
    """Apply a nested-JSON parameter object to ``base`` (default: the defaults)."""
    return apply_overrides(base or Config(), flatten(nested))


def scenario_config(name: str, base: Config | None = None) -> Config:
    """The config of scenario ``name`` (:data:`flexarm_core.config.scenarios.SCENARIOS`): its overrides applied to
    ``base`` (default: the defaults); KeyError lists the known names."""
    try:
        return apply_overrides(base or Config(), SCENARIOS[name].overrides)
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None

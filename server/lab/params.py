"""The parameter store: what the next run starts with, and the live run's own copy.

One lock guards both; nothing here does I/O or waits on the loop, so holding the lock
costs microseconds. A PATCH during a run changes the run's copy (``to_run``) and, only if
asked, the defaults as well (``docs/server.md``, "PATCH scope").
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Mapping
from typing import Any

from flexarm_core import Config, ParamError, apply_overrides, config_to_nested, scenario_config
from flexarm_core.config.scenarios import DEFAULT_SCENARIO
from server.configs import build_config


class ParamStore:
    """Defaults (``config``), the scenario they came from, and the live (or last) run's config."""

    def __init__(self, *, sample_time_s: float) -> None:
        base = Config()
        self._lock = threading.Lock()
        self._config = dataclasses.replace(base, run=dataclasses.replace(base.run, sample_time=sample_time_s))
        self._run_config = self._config
        # the defaults are the default scenario's preset (tests/core/test_default_scenario.py): a run started
        # from them, on the dashboard or by the API with no scenario, is recorded under its name
        self._scenario = DEFAULT_SCENARIO if scenario_config(DEFAULT_SCENARIO) == base else "custom"

    @property
    def config(self) -> Config:
        """What the next run starts with."""
        with self._lock:
            return self._config

    @property
    def run_config(self) -> Config:
        """The live (or last) run's parameters, with its mid-run changes."""
        with self._lock:
            return self._run_config

    @property
    def scenario(self) -> str:
        with self._lock:
            return self._scenario

    @scenario.setter
    def scenario(self, name: str) -> None:
        with self._lock:
            self._scenario = name

    def defaults(self) -> dict[str, Any]:
        return config_to_nested(self.config)

    def validated_defaults(self, flat: Mapping[str, Any]) -> Config:
        """The defaults with ``flat`` applied, not stored yet; ParamError names a bad key."""
        return apply_overrides(self.config, flat)

    def set_defaults(self, config: Config) -> None:
        with self._lock:
            self._config = config

    def select_scenario(self, name: str) -> None:
        """Make scenario ``name``'s preset the defaults (keeps the sample time)."""
        config = build_config(self.config, scenario=name)
        with self._lock:
            self._config, self._scenario = config, name

    def preset_of(self, config: Config) -> str | None:
        """The name of the scenario the defaults came from if ``config`` is exactly its preset (at the server's
        sample time), else None: a run started from the untouched defaults is recorded under that name."""
        name = self.scenario
        try:
            preset = build_config(self.config, scenario=name)
        except ParamError:  # "custom": no preset's
            return None
        return name if preset == config else None

    def begin_run(self, config: Config, scenario: str | None) -> None:
        with self._lock:
            self._run_config = config
            if scenario:  # every view (REST, each dashboard) names the scenario of the run it shows
                self._scenario = scenario

    def patch_run(self, flat: Mapping[str, Any]) -> None:
        """Record in the run's copy a change the loop has accepted."""
        with self._lock:
            self._run_config = apply_overrides(self._run_config, flat)

"""Run a closed loop offline, as fast as the machine allows."""

from __future__ import annotations

from flexarm_core.config.params import Config
from flexarm_core.run.known_shadow import result_with_shadow
from flexarm_core.run.session import RunResult, RunSession


def simulate(config: Config, *, seed: int = 0) -> RunResult:
    """Step :class:`RunSession` on the simulated arm for ``config.run.duration`` seconds; the summary holds the
    ratios to the known-omega0 shadow run (:func:`flexarm_core.run.known_shadow.result_with_shadow`)."""
    session = RunSession(config, seed=seed)
    n = round(config.run.duration / config.run.sample_time)
    step = session.step
    for _ in range(n):
        step()
    return result_with_shadow(session)

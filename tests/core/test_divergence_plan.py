"""The detector's plan derives its calm bound from its params, at the start and after a mid-run change."""

from __future__ import annotations

import dataclasses

from flexarm_core.config.params import Config
from flexarm_core.supervise.divergence import _CALM, DivergenceDetector


def test_calm_bound_follows_a_mid_run_change_of_the_bound() -> None:
    params = Config().divergence
    det = DivergenceDetector(params, sample_time=2e-3, omega0=9.0)
    bound = params.max_tip_error
    # the same product as the detector's test once wrote inline, in its order: equal bit for bit
    assert det.plan.calm_sq == _CALM * bound * bound
    det.params = dataclasses.replace(params, max_tip_error=2.0 * bound)
    assert det.plan.calm_sq == _CALM * (2.0 * bound) * (2.0 * bound)
    assert det.plan.n == det.n  # the window stays

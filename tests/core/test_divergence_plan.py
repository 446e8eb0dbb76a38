"""The detector's plan derives the compiled step's bounds from its params, at the start and after a mid-run change."""

from __future__ import annotations

import dataclasses

from flexarm_core.config.params import Config
from flexarm_core.supervise import loss_kernel as k
from flexarm_core.supervise.divergence import DivergenceDetector


def test_the_kernels_bounds_follow_a_mid_run_change_of_the_params() -> None:
    params = Config().divergence
    det = DivergenceDetector(params, sample_time=2e-3, omega0=9.0)
    assert det.plan.values[k.MAX_TIP_ERROR] == params.max_tip_error and det.plan.values[k.ENABLED] == 1.0
    det.params = dataclasses.replace(params, max_tip_error=2.0 * params.max_tip_error, enabled=False)
    assert det.plan.values[k.MAX_TIP_ERROR] == 2.0 * params.max_tip_error and det.plan.values[k.ENABLED] == 0.0
    assert det.plan.n == det.n and det.plan.values[k.N] == det.n  # the window stays
    # a constant error far above the new bound: disabled, the detector never fires
    assert all(det.update(10.0, saturated=False) is None for _ in range(3 * det.n)) and not det.lost

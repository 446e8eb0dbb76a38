"""The compiled residual monitor (flexarm_core.identify.monitor_kernel): the bits of the Python rule it replaced.

The monitor's behaviour is checked on closed forms and in the loop (test_residual_monitor.py) and a
batch against its runs one by one (test_one_definition.py); here: sample for sample, the compiled rule
fires where the Python rule it replaced (bench/python_monitor.py) fired, with the same ratio, mismatch
and significance, for one run and for a batch, through judged, quiet and identifying samples and rearms.
"""

from __future__ import annotations

import math

import numpy as np

from bench.python_monitor import PythonResidualMonitor
from flexarm_core.config.params import EstimatorParams
from flexarm_core.identify.monitor import ResidualMonitor
from flexarm_core.identify.running_fit import RunningFit

TS = 2e-3  # s, the default sample time
SIZE = 6


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _inputs(seed: int, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The link equation's two sides of SIZE arms (accel, phi), the torque, and which samples are judged."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * TS
    w_true = np.array([6.0, 9.0, 12.0, 9.2, 20.0, 9.0])  # judged against 9: most members are off
    moving = (np.arange(steps) % 600 < 400)[:, None]  # rests: too little motion, the dwell restarts
    phi = moving * np.sin(np.outer(t, np.full(SIZE, 5.0))) * 0.02 + rng.normal(0.0, 2e-4, (steps, SIZE))
    phi[:, 5] = 0.0  # a member without motion: quiet, never judged
    accel = phi * w_true**2 + rng.normal(0.0, 0.05, phi.shape)
    gamma = rng.normal(0.0, 1e-3, phi.shape)
    judged = rng.random(phi.shape) < 0.8  # members identifying are not judged
    return accel, phi, gamma, judged


def test_one_run_and_a_batch_are_the_python_rule_bit_for_bit() -> None:
    p = EstimatorParams(residual_time=0.02, residual_window=0.2)  # a short dwell: many firings
    accel, phi, gamma, judged = _inputs(11, 3000)
    rng = np.random.default_rng(5)
    fit, ref_fit = (RunningFit(window=p.residual_window, sample_time=TS, n_over_c=0.1) for _ in range(2))
    fit.members(SIZE)
    ref_fit.members(SIZE)
    batch = ResidualMonitor(p, sample_time=TS, fit=fit, size=SIZE)
    ref = PythonResidualMonitor(p, sample_time=TS, fit=ref_fit, size=SIZE)
    one_fit = RunningFit(window=p.residual_window, sample_time=TS, n_over_c=0.1)
    one = ResidualMonitor(p, sample_time=TS, fit=one_fit)
    ref_one = PythonResidualMonitor(p, sample_time=TS, fit=one_fit)
    fired_total = 0
    for k in range(accel.shape[0]):
        fit.accumulate(accel[k], phi[k], gamma[k])
        ref_fit.accumulate(accel[k], phi[k], gamma[k])
        fired, want = batch.update(np.full(SIZE, 9.0), judged[k]), ref.update(np.full(SIZE, 9.0), judged[k])
        np.testing.assert_array_equal(fired, np.broadcast_to(want, (SIZE,)), err_msg=f"sample {k}")
        np.testing.assert_array_equal(batch.ratio, np.broadcast_to(ref.ratio, (SIZE,)), err_msg=f"sample {k}")
        # the same IEEE operations in the same order: equal to the last bit
        np.testing.assert_array_equal(batch.mismatch, np.broadcast_to(ref.mismatch, (SIZE,)))
        np.testing.assert_array_equal(batch.significance, np.broadcast_to(ref.significance, (SIZE,)))
        # member 3 as one run, both monitors on one fit
        one_fit.accumulate(float(accel[k, 3]), float(phi[k, 3]), float(gamma[k, 3]))
        assert one.update(9.0, bool(judged[k, 3])) == ref_one.update(9.0, bool(judged[k, 3])), k
        assert _same(one.ratio, ref_one.ratio) and (one.mismatch, one.significance) == (
            ref_one.mismatch, ref_one.significance), k  # fmt: skip
        rearm = rng.random(SIZE) < 0.01  # an identification ended
        batch.rearm(rearm)
        ref.rearm(rearm)
        if rearm[3]:
            one.rearm()
            ref_one.rearm()
        fired_total += int(np.count_nonzero(fired))
    assert fired_total > 10  # the off members did fire, again and again

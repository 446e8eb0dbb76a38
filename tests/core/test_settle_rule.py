"""The settle rule at a fast link mode (bench_trust's failures at omega0 above ~50 rad/s, issue 9).

On main 875b1ac the rule wanted 25 consecutive conditioned candidates (0.05 s) within 0.2 %. At a
light tip (1-2 g, omega0 56-80 rad/s) the algebraic candidate's denominator crosses zero every half
period of the link mode (41 ms at 77 rad/s), each crossing cleared the window, and the candidate
ripples at harmonics of omega0 by more than 0.2 %: every identification failed "not settled", the
residual monitor (rightly: omega0 9 in use is wrong) re-fired after each failure, 18 times in 10 s.
Now the rule judges the candidates averaged over one period of the link mode
(:func:`flexarm_core.supervisor.period_samples`); the truth is the simulation's.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from flexarm_core import apply_overrides, omega0_from_tip_mass, simulate
from flexarm_core.batch import run_batch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import bench_trust

OFF = 0.02  # "more than 2 % off the truth": the error issue 9 forbids in an accepted estimate


def _bench_run(i: int, *, duration: float) -> tuple[object, float]:
    """Run ``i`` of 200 of bench_trust's cell (algebraic, 1x noise, no payload change), cut to ``duration`` s."""
    m = float(bench_trust.tip_masses(200)[i])
    cfg = apply_overrides(bench_trust.config_of(bench_trust.Cell("algebraic", 1.0, False), m),
                          {"run.duration": duration})  # fmt: skip
    truth = omega0_from_tip_mass(m, stiffness=cfg.plant.stiffness, length=cfg.plant.length)
    return simulate(cfg, seed=i), truth


# (run index of 200 = seed, what main did): tip masses 1.00, 1.07, 1.11 and 2.00 g, omega0 80.0, 77.3, 75.9
# and 56.5 rad/s. On main every identification of runs 0, 2, 3 failed (18 re-identifications in 10 s,
# the run ended on the guess 9), run 20's first one failed "not settled".
@pytest.mark.parametrize("i", [0, 2, 3, 20])
def test_fast_link_mode_first_identification_is_accepted_and_right(i: int) -> None:
    r, truth = _bench_run(i, duration=1.5)
    ids = r.summary["identifications"]
    first = ids[0]
    assert first["accepted"], first
    assert abs(first["omega0_estimate"] / truth - 1.0) <= OFF, (first, truth)
    assert [d["reason"] for d in ids] == ["start"], ids  # no re-identification after a right omega0
    assert r.summary["omega0_final"] == first["omega0_estimate"]


def test_period_samples_is_one_period_of_the_mode_within_the_cap() -> None:
    from flexarm_core.supervisor import period_samples  # here: the other tests also run on main 875b1ac

    ts = 2e-3
    # 2 pi / (omega0 Ts) samples: 39.27 at 80 rad/s -> 39; the cap (two 25-sample settle windows) from 63 rad/s down.
    assert period_samples(80.0, sample_time=ts, cap=50) == round(2 * math.pi / (80.0 * ts)) == 39
    assert period_samples(62.0, sample_time=ts, cap=50) == 50
    assert period_samples(9.0, sample_time=ts, cap=50) == 50
    assert period_samples(1e6, sample_time=ts, cap=50) == 1  # at least the candidate itself


def test_batch_settle_rule_equals_single_runs_at_fast_modes() -> None:
    """The period average in the batch engine: the same identifications, bit for bit (the values are
    sums over a ring in the same order), over light tips where it decides, and the nominal arm."""
    cell = bench_trust.Cell("algebraic", 1.0, False)
    masses = [float(bench_trust.tip_masses(200)[i]) for i in (0, 2, 20)] + [0.0277]
    configs = [apply_overrides(bench_trust.config_of(cell, m), {"run.duration": 1.5, "divergence.enabled": False})
               for m in masses]  # fmt: skip
    seeds = [0, 2, 20, 5]
    batch = run_batch(configs, seeds, record=True)
    for b, (cfg, seed) in enumerate(zip(configs, seeds, strict=True)):
        single = simulate(cfg, seed=seed)
        np.testing.assert_array_equal(batch.columns["omega0_used"][b], single.columns["omega0_used"])
        np.testing.assert_array_equal(batch.columns["omega0_estimate"][b], single.columns["omega0_estimate"])
        keys = tuple(batch.identifications[b][0])
        assert batch.identifications[b] == [{k: d[k] for k in keys} for d in single.summary["identifications"]]
    assert all(member[0]["accepted"] for member in batch.identifications)

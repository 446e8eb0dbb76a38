"""``controller.first_tuning = "safe"``: the first controller is stable on every arm the tip-mass
range allows (issue 9's loss of control at the top of the range, issue 13's "first controller safe
across the band").

The safe tuning comes from the linear loop matrix (flexarm_core.control.discrete.full_loop_matrix, itself
checked against python-control in test_discretisation.py). Independently of it, the nonlinear
simulator (Coulomb friction, quantised and noisy sensors) shows the guess-9 loop diverging on the
stiffest arm and the safe loop holding it.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import apply_overrides, scenario_config, simulate
from flexarm_core.batch import run_batch
from flexarm_core.config.params import Config, ParamError, tip_mass_from_omega0
from flexarm_core.control import first_tuning as ft
from flexarm_core.control.first_tuning import arm_range, first_tuning, safe_tuning, spectral_radii
from flexarm_core.control.tuning import pole_table
from tests.test_batch_parity import _assert_member_is_single_run
from tests.unheld import payload_unheld

SAFE = apply_overrides(Config(), {"controller.first_tuning": "safe"})
TABLE = pole_table(SAFE)  # the defaults' outer-pole table, built once for the tests here (flexarm_core.control.plan)


def _radii(config: Config, tuning: float, n: int) -> np.ndarray:
    lo, hi = arm_range(config)
    grid = np.geomspace(lo, hi, n)
    table = TABLE if config is SAFE else pole_table(config)
    return np.array([spectral_radii(config, tuning, np.array([w]), table=table)[0] for w in grid])


def test_the_safe_tuning_is_stable_on_a_finer_grid_and_the_lowest_that_is() -> None:
    safe = safe_tuning(SAFE, TABLE)
    assert safe is not None
    # 8x the grid the search used (48): stable everywhere, not just at its points
    assert (_radii(SAFE, safe, 384) < 1.0).all()
    # the tuning 1 % lower (10x the search's resolution) leaves some stiff arm unstable or nearly so:
    # its slowest pole decays slower than MIN_DECAY there (the search's definition of stable)
    below = _radii(SAFE, 0.99 * safe, 384)
    assert below.max() >= np.exp(-0.05 * SAFE.run.sample_time)
    # the paper's guess diverges on the stiff end of the range (the loss of control it fixes)
    assert _radii(SAFE, 9.0, 48).max() > 1.0


def test_a_guess_below_the_safe_tuning_is_raised_and_one_above_is_kept() -> None:
    safe = safe_tuning(SAFE, TABLE)
    assert safe is not None and 9.0 < safe < 20.0  # with the default poles (about 14 rad/s)
    assert first_tuning(SAFE, table=TABLE) == safe
    assert first_tuning(apply_overrides(SAFE, {"controller.omega0_initial": 20.0}), table=TABLE) == 20.0
    assert first_tuning(Config()) == 9.0  # the paper's: the guess
    # a run that does not adapt asked for its guess's controller (fixed-omega0, the known-omega0 replay)
    assert first_tuning(apply_overrides(SAFE, {"controller.adapt": False})) == 9.0


@pytest.mark.parametrize("tuning", ["guess", "safe"])
def test_the_stiffest_arm_in_the_nonlinear_simulator(tuning: str) -> None:
    """1 g tip (omega0 80 rad/s), no adaptation so the first controller acts alone: guess 9 diverges
    (the tip error passes 0.5 rad), the safe tuning's controller holds it."""
    base = scenario_config("paper-exp1")
    stiff = tip_mass_from_omega0(arm_range(base)[1], stiffness=base.plant.stiffness, length=base.plant.length)
    omega0 = 9.0 if tuning == "guess" else safe_tuning(base)
    assert omega0 is not None
    config = apply_overrides(base, {"plant.tip_mass": stiff, "controller.adapt": False,
                                    "controller.omega0_initial": omega0, "divergence.enabled": False,
                                    "run.duration": 3.0})  # fmt: skip
    cols = simulate(config, seed=0).columns
    error = np.abs(cols["theta_t_true"] - cols["theta_t_ref"])
    if tuning == "guess":
        assert error.max() > 0.5
    else:
        # tuned 5.7x below the link, its feedforward theta_t*''/omega0^2 is 32x too big: the tip runs
        # 0.14 rad off during the 1 rad move, but the loop is stable: bounded, and at rest again
        # (the move ends at 1.5 s) it settles to ~1 mrad (friction and gauge noise; the loop tuned
        # at the true 80 rad/s sits at 3-8 mrad over the same seconds)
        assert error.max() < 0.2
        assert error[cols["t"] > 2.5].max() < 0.03 * error.max()


def test_the_run_starts_on_the_safe_tuning_and_the_batch_does_the_same() -> None:
    config = payload_unheld({"controller.first_tuning": "safe", "run.duration": 1.0})
    single = simulate(config, seed=3)
    assert single.columns["omega0_used"][0] == safe_tuning(config) == single.summary["omega0_first_tuning"]
    assert single.summary["omega0_initial"] == 9.0  # the guess stays the guess in the record
    stiff = apply_overrides(config, {"plant.tip_mass": 0.002})
    batch = run_batch([config, stiff], [3, 4], record=True)
    for i, (member, seed) in enumerate(((config, 3), (stiff, 4))):
        _assert_member_is_single_run(batch, i, member, seed)


def test_no_safe_tuning_is_refused_up_front(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where no tuning is stable over the whole range the one validation refuses "safe" up front,
    naming the parameter and the range. (No in-range poles and sample time found here lack a safe
    tuning: outer poles 1-85 rad/s give 2.5-73 rad/s. So the margin is raised past reach instead.)"""
    monkeypatch.setattr(ft, "MIN_DECAY", 1e4)  # every pole must decay within 0.1 ms: none does
    refused = r"controller.first_tuning: safe: no omega0 in the arms' range \[2.53, 80\]"
    with pytest.raises(ParamError, match=refused):
        apply_overrides(Config(), {"controller.first_tuning": "safe"})
    apply_overrides(Config(), {"controller.adapt": False, "controller.first_tuning": "safe"})  # keeps its guess

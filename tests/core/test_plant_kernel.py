"""The compiled sample step (flexarm_core.arm.plant_kernel): the same bits as interpreted, one definition for all.

The physics is checked elsewhere against closed forms and solve_ivp (test_plant_integration.py); here:
the compiled code gives the bits of the same source interpreted by CPython (numba without fastmath
neither fuses nor reorders) and of the step in plain Python floats it replaced (bench/python_plant.py),
and a batch member's trajectory is a single arm's, bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.python_plant import PythonArmPlant
from flexarm_core.arm.plant import ArmBatch, ArmPlant
from flexarm_core.config.params import PlantParams

ROOT = Path(__file__).resolve().parents[2]
TS = 0.002
#: the nominal arm, a light and a heavy tip, and the nominal arm without Coulomb friction
PLANTS = [
    PlantParams(),
    dataclasses.replace(PlantParams(), tip_mass=0.005),
    dataclasses.replace(PlantParams(), tip_mass=0.4),
    dataclasses.replace(PlantParams(), coulomb_torque=0.0),
]


def _voltages(seed: int, n: int) -> list[float]:
    """Bursts of random voltage [V] with rests at 0 V and small drives: slipping, reversals, sticking,
    breakaways (the default run has a few hundred friction events in 3000 samples; this has more)."""
    rng = np.random.default_rng(seed)
    u = rng.normal(0.0, 2.0, n) * (rng.uniform(size=n) < 0.7)
    u[rng.uniform(size=n) < 0.1] *= 0.01  # within the static friction: the motor sticks
    return [float(v) for v in u]


def _run(arm: ArmPlant | PythonArmPlant, voltages: list[float]) -> list[tuple[float, ...]]:
    out = []
    for v in voltages:
        arm.step(v)
        out.append((*arm.x, float(arm.stuck)))
    return out


@pytest.mark.parametrize("plant", PLANTS, ids=["nominal", "light", "heavy", "no-friction"])
def test_compiled_step_gives_the_python_float_steps_bits(plant: PlantParams) -> None:
    u = _voltages(1, 4000)
    assert _run(ArmPlant(plant, sample_time=TS), u) == _run(PythonArmPlant(plant, sample_time=TS), u)


INTERPRETED = r"""
import json, sys
from flexarm_core.config.params import PlantParams
from flexarm_core.arm.plant import ArmPlant
from tests.core.test_plant_kernel import PLANTS, TS, _run, _voltages
print(json.dumps([[[v.hex() for v in row] for row in _run(ArmPlant(p, sample_time=TS), _voltages(2, 600))]
                  for p in PLANTS]))
"""


def test_compiled_step_gives_its_own_source_interpreted_bits() -> None:
    # NUMBA_DISABLE_JIT: the kernel's functions run as plain Python (the same source, CPython's IEEE doubles)
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", INTERPRETED], env=env, cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    interpreted = json.loads(out.stdout.splitlines()[-1])
    compiled = [[[v.hex() for v in row] for row in _run(ArmPlant(p, sample_time=TS), _voltages(2, 600))]
                for p in PLANTS]  # fmt: skip
    assert compiled == interpreted


def test_batch_members_are_single_arms_bit_for_bit() -> None:
    members = [PLANTS[i % len(PLANTS)] for i in range(10)]  # repeated plants share a table
    u = np.array([_voltages(10 + i, 1500) for i in range(len(members))])  # (B, n)
    batch = ArmBatch(members, sample_time=TS)
    states = []
    for k in range(u.shape[1]):
        batch.step(u[:, k])
        states.append(np.vstack([batch.x, batch.stuck]))
    trajectories = np.array(states)  # (n, 5, B)
    for i, plant in enumerate(members):
        single = np.array(_run(ArmPlant(plant, sample_time=TS), [float(v) for v in u[i]]))
        np.testing.assert_array_equal(trajectories[:, :, i], single, err_msg=f"member {i}")


def test_a_batch_step_leaves_a_kept_state_as_it_was() -> None:
    # the batch engine records x[2] of sample k, then steps: the kernel writes into a new array
    batch = ArmBatch(PLANTS[:2], sample_time=TS)
    batch.step(np.array([3.0, -3.0]))
    kept, before = batch.x[2], batch.x[2].copy()
    batch.step(np.array([3.0, -3.0]))
    np.testing.assert_array_equal(kept, before)
    assert not np.array_equal(batch.x[2], before)


def test_a_batch_refuses_a_voltage_of_the_wrong_shape_and_plants_of_the_wrong_count() -> None:
    batch = ArmBatch(PLANTS[:2], sample_time=TS)
    with pytest.raises(ValueError, match=r"voltage of shape \(3,\) for a batch of 2"):
        batch.step(np.zeros(3))
    with pytest.raises(ValueError, match="3 plants for a batch of 2"):
        batch.set_plants(PLANTS[:3])


def test_an_integer_voltage_and_numpy_scalars_step_like_floats() -> None:
    # the kernel has one compiled signature: other number types are converted, not compiled anew
    a, b = ArmPlant(PLANTS[0], sample_time=TS), ArmPlant(PLANTS[0], sample_time=TS)
    for _ in range(20):
        a.step(1)
        b.step(np.float64(1.0))
    b.x = [np.float64(v) for v in b.x]
    b.stuck = np.bool_(b.stuck)
    a.step(2.0)
    b.step(2.0)
    assert list(a.x) == list(b.x) and a.stuck == b.stuck

"""The lab's questions as the handout states them, and the truth the first-move questions are graded on."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from flexarm_core import Config
from flexarm_core.config.params import omega0_from_tip_mass
from flexarm_core.control.trajectory import RestToRest
from flexarm_core.run.configure import apply_overrides
from flexarm_core.run.simulator import simulate
from server.seats.lab import PEAK_ACCELERATION_FACTOR, QUESTIONS, peak_deflection

HANDOUT = Path(__file__).resolve().parents[1] / "docs" / "lab" / "README.md"


def test_the_handout_states_the_questions_the_server_grades() -> None:
    text = HANDOUT.read_text(encoding="utf-8")
    rows = re.findall(r"^\| `([a-z0-9_]+)` \| ([^|]+) \| ([0-9.]+) % \| ([^|]+) \|$", text, re.M)
    assert [(qid, unit.strip(), float(tol), graded.strip()) for qid, unit, tol, graded in rows] == [
        (q.id, q.unit, q.rel_tolerance * 100, q.graded) for q in QUESTIONS]
    for q in QUESTIONS:  # each question has its section, in order
        assert f"`{q.id}`" in text.split("## Handing in")[0]
    assert "9.372" in text and f"{PEAK_ACCELERATION_FACTOR:.3f}" == "9.372"


def test_the_peak_deflection_is_the_references_peak_acceleration_over_omega0_squared() -> None:
    config = Config()
    reference = RestToRest(config.trajectory)
    start = reference.move_start(0)
    t = np.linspace(start, start + config.trajectory.move_time, 100_001)
    peak = float(np.max(np.abs(reference.sample(t)[2])))  # the reference's own theta_t'' [rad/s^2]
    omega0 = 14.0
    # 1e-6: the grid's 1e-5 s spacing leaves the sampled peak below the closed form by ~1e-9 relative
    assert peak_deflection(omega0, amplitude_rad=config.trajectory.amplitude,
                           move_time_s=config.trajectory.move_time) == pytest.approx(peak / omega0**2, rel=1e-6)
    assert peak_deflection(omega0, amplitude_rad=-0.5, move_time_s=2.0) == pytest.approx(
        0.5 * PEAK_ACCELERATION_FACTOR / (4.0 * omega0**2), rel=1e-12)


@pytest.mark.parametrize("tip_mass", [0.015, 0.03, 0.06])  # both ends of the class's range and between
def test_a_run_tuned_for_its_omega0_measures_the_predicted_deflection(tip_mass: float) -> None:
    omega0 = omega0_from_tip_mass(tip_mass)
    config = apply_overrides(Config(), {"plant.tip_mass": tip_mass, "controller.omega0_initial": omega0})
    predicted = peak_deflection(omega0, amplitude_rad=config.trajectory.amplitude,
                                move_time_s=config.trajectory.move_time)
    for seed in range(3):
        result = simulate(config, seed=seed)
        move = result.summary["moves"][0]
        t = result.columns["t"]
        window = (t >= move["t_start"]) & (t < move["window_end"])
        measured = float(np.max(np.abs(result.columns["theta_m"][window] - result.columns["theta_t"][window])))
        # the handout's 5 % for deflection_measured: the measured peak must stay inside it on every run
        assert measured == pytest.approx(predicted, rel=0.05), (tip_mass, seed, measured / predicted - 1)

"""Issue 13 at 2x noise: the identification probe sized to the noise measured at rest before it (probe.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_core import Config, ParamError, apply_overrides, scenario_config, simulate, tip_mass_from_omega0
from flexarm_core.batch import run_batch

SIZED = {
    "trajectory.probe_amplitude": 0.02, "trajectory.probe_time": 0.5, "trajectory.probe_rest": 1.0,
    "trajectory.probe_listen": 0.2, "trajectory.probe_per_noise": 2500.0, "trajectory.probe_amplitude_max": 0.1,
    "estimator.early_update": True, "run.known_shadow_max": 0.0,
}  # fmt: skip
SIGMA = Config().sensors.torque_noise_std  # 1e-5 N m


def _diff_std(x: np.ndarray) -> float:
    from flexarm_core.control.probe import noise_std  # here: the other tests fail one by one on a tree without it

    d = np.diff(x)
    return float(noise_std(float(np.sum(d * d)), d.size))


def test_noise_std_from_differences_sees_the_white_noise_not_the_slow_motion() -> None:
    rng = np.random.default_rng(7)
    n, sigma, h = 2000, 1e-5, 2e-3
    t = np.arange(n) * h
    slow = 3e-5 * np.sin(2.0 * np.pi * 1.5 * t)  # a 1.5 Hz motion three times the noise
    x = slow + sigma * rng.standard_normal(n) + 4e-4  # and an offset of the gauge
    # sigma^2 from N differences has a relative standard error sqrt(3/N) (adjacent differences share a
    # sample), so sigma's is 0.5 sqrt(3/N) = 1.9 % at N = 2000; 8 % is four of them. The slow motion adds
    # (2 pi f h)^2 A^2 / 4 = 8e-4 sigma^2 to the mean square: negligible.
    assert _diff_std(x) == pytest.approx(sigma, rel=0.08)
    assert np.std(x) > 2.0 * sigma  # the plain std measures the motion: the reason for the differences


def test_sized_amplitude_is_proportional_to_the_noise_between_its_floor_and_its_cap() -> None:
    from flexarm_core.control.probe import sized_amplitude

    tr = apply_overrides(Config(), SIZED).trajectory
    assert sized_amplitude(1.0e-5, tr) == pytest.approx(0.025, rel=1e-12)  # 2500 rad/(N m) x 1e-5 N m
    assert sized_amplitude(2.0e-5, tr) == pytest.approx(0.05, rel=1e-12)
    assert sized_amplitude(1.0e-6, tr) == 0.02  # below the floor: probe_amplitude
    assert sized_amplitude(1.0e-3, tr) == 0.1  # above the cap: probe_amplitude_max
    arr = sized_amplitude(np.array([1e-6, 1e-5, 1e-3]), tr)  # the batch form: the same numbers
    assert arr.tolist() == [sized_amplitude(v, tr) for v in (1e-6, 1e-5, 1e-3)]


@pytest.mark.parametrize("noise", [1.0, 2.0])
def test_the_probe_takes_the_amplitude_of_the_noise_measured_while_listening(noise: float) -> None:
    cfg = apply_overrides(scenario_config("probe-first-move"), {
        **SIZED, "sensors.torque_noise_std": noise * SIGMA, "run.duration": 0.8,
    })  # fmt: skip
    r = simulate(cfg, seed=3)
    sized = [e for e in r.events if e["type"] == "probe_sized"]
    assert len(sized) == 1 and sized[0]["t"] == pytest.approx(0.2)  # once, at the probe's start
    ev = sized[0]
    assert ev["samples"] == 100  # 0.2 s of listening at 2 ms
    # 100 samples: sigma's relative standard error 0.5 sqrt(3/99) = 8.7 %; 30 % is 3.5 of them
    assert ev["noise_std"] == pytest.approx(noise * SIGMA, rel=0.3)
    assert ev["amplitude"] == pytest.approx(min(max(2500.0 * ev["noise_std"], 0.02), 0.1), rel=1e-12)
    c = r.columns
    turn = int(np.searchsorted(c["t"], 0.2 + 0.25 - 1e-9))  # the probe's turn: the reference at its amplitude
    assert c["theta_t_ref"][turn] == pytest.approx(ev["amplitude"], rel=1e-12)
    assert np.all(c["theta_t_ref"][c["t"] < 0.2 + 1e-9] == 0.0)  # at rest while listening
    # the first identification counts from the probe, not from the rest before it
    assert r.summary["identifications"][0]["t_start"] == pytest.approx(0.2)


def test_at_2x_noise_a_cell_the_fixed_probe_fails_is_identified_before_the_move_by_the_sized_probe() -> None:
    """omega0 = 8 rad/s, seed 1, 2x noise: the fixed 0.02 rad probe's identification did not settle by the
    freeze (bench_first_move's failing cells), the one sized to the noise is accepted before the move."""
    w, seed = 8.0, 1
    common = {"plant.tip_mass": tip_mass_from_omega0(w), "sensors.torque_noise_std": 2.0 * SIGMA,
              "run.duration": 1.6, "run.known_shadow_max": 0.0}  # fmt: skip
    fixed = apply_overrides(scenario_config("probe-first-move"), {
        **common, "trajectory.probe_per_noise": 0.0, "trajectory.probe_listen": 0.0,
        "trajectory.probe_amplitude": 0.02, "estimator.settle_extension": 0.0,  # the freeze at Delta, as measured
    })  # fmt: skip
    first = simulate(fixed, seed=seed).summary["identifications"][0]
    assert not first["accepted"] and first["verdict"] == "not_settled"
    r = simulate(apply_overrides(scenario_config("probe-first-move"), common), seed=seed)  # the scenario's probe
    sized = [e for e in r.events if e["type"] == "probe_sized"]
    assert len(sized) == 1 and sized[0]["amplitude"] > 0.04  # about twice the fixed one at twice the noise
    first = r.summary["identifications"][0]
    assert first["accepted"] and first["t_update"] < 0.2 + 0.5 + 1.0  # before the first move
    assert abs(first["omega0_estimate"] / w - 1.0) < 0.01  # 1 %: issue 9's accuracy of an accepted estimate


@pytest.mark.parametrize(
    ("overrides", "key", "match"),
    [
        ({"trajectory.probe_per_noise": 2500.0, "trajectory.probe_listen": 0.2}, "trajectory.probe_per_noise",
         r"there is none \(trajectory.probe_amplitude = 0\)"),
        ({**SIZED, "trajectory.probe_listen": 0.002}, "trajectory.probe_listen", r"at least 0.004 s"),
        ({**SIZED, "trajectory.probe_listen": 0.5}, "trajectory.probe_listen", r"below estimator.delta"),
        ({**SIZED, "trajectory.probe_amplitude_max": 0.01}, "trajectory.probe_amplitude_max", r"at least the floor"),
    ],
)  # fmt: skip
def test_a_sized_probe_that_cannot_work_is_refused_naming_the_key(
    overrides: dict[str, object], key: str, match: str
) -> None:
    with pytest.raises(ParamError, match=match) as info:
        apply_overrides(Config(), overrides)
    assert info.value.key == key


def test_new_keys_have_their_range() -> None:
    with pytest.raises(ParamError, match=r"trajectory.probe_listen.*\[0, 5\] s"):
        apply_overrides(Config(), {"trajectory.probe_listen": 6.0})
    with pytest.raises(ParamError, match=r"trajectory.probe_amplitude_max.*\[0, 0.5\] rad"):
        apply_overrides(Config(), {"trajectory.probe_amplitude_max": -1.0})


def test_the_batch_engine_refuses_a_sized_probe_it_cannot_share() -> None:
    cfg = apply_overrides(Config(), {**SIZED, "run.duration": 0.1})
    with pytest.raises(ValueError, match=r"trajectory.probe_per_noise > 0 .* not modelled by the batch engine"):
        run_batch([cfg], [0])


def test_listening_without_sizing_only_delays_the_probe() -> None:
    """probe_listen with probe_per_noise = 0: the fixed probe, later by the listening rest."""
    base = apply_overrides(Config(), {"trajectory.probe_amplitude": 0.02, "run.duration": 0.1})
    later = apply_overrides(base, {"trajectory.probe_listen": 0.3})
    from flexarm_core.control.trajectory import RestToRest, first_move_start

    a, b = RestToRest(base.trajectory), RestToRest(later.trajectory)
    assert first_move_start(later.trajectory) == pytest.approx(first_move_start(base.trajectory) + 0.3)
    for t in (0.05, 0.2, 0.4):
        assert b.evaluate(t + 0.3) == pytest.approx(a.evaluate(t), rel=1e-9, abs=1e-12)
    assert math.isclose(b.evaluate(0.25)[0], 0.0)  # still at rest inside the listening time

"""The voltage the sensors' noise drives through the loop, and the outer pole that bounds it.

On main the loop tuned at the right omega0 of the softest arm the tip-mass range allows (1 kg,
2.53 rad/s) drove the amplifier bang-bang: +-10 V in 49 % of the samples at rest, for the whole
run, at the default noise, with nothing in the summary saying so.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from flexarm_core import Config, RunSession, apply_overrides, simulate
from flexarm_core.config.params import tip_mass_from_omega0
from flexarm_core.control.discrete import full_loop_matrix, inner_discrete, outer_discrete
from flexarm_core.control.noise_voltage import lyapunov_sum, noise_voltage_rms
from flexarm_core.control.tuning import (
    POLE_RESOLUTION,
    TABLE_TOLERANCE,
    outer_choice,
    solve_outer_pole,
    tuned_outer_pole,
)

BASE = Config()


def _known_loop(omega0: float, **extra: object) -> Config:
    """The loop tuned at the truth, no adaptation, resting at 0 (no move): only the noise drives it."""
    return apply_overrides(BASE, {
        "plant.tip_mass": tip_mass_from_omega0(omega0), "controller.omega0_initial": omega0,
        "controller.adapt": False, "estimator.auto_reidentify": False, "trajectory.amplitude": 0.0,
        "run.duration": 8.0, "run.known_shadow_max": 0.0, **extra,
    })  # fmt: skip


@pytest.mark.parametrize("omega0", [6.0, 9.0, 15.0, 30.0])
def test_the_predicted_noise_voltage_is_the_simulated_arms(omega0: float) -> None:
    """Against the nonlinear simulated arm (Coulomb friction, the encoder's rounding, the amplifier's
    clip; none active enough here to matter), the limit off so the set pole runs."""
    cfg = _known_loop(omega0, **{"controller.max_noise_voltage": 0.0})
    w = cfg.plant.omega0  # the tip mass's omega0 (eq 5), the loop's tuning too
    predicted = noise_voltage_rms(cfg, w, cfg.controller.outer_pole)
    u = simulate(cfg, seed=3).columns["u"][500:]  # after the first second's start transient
    assert np.abs(u).max() < cfg.plant.voltage_limit  # linear regime: the model's domain
    measured = float(np.sqrt(np.mean(u**2)))
    # 3500 samples of a nearly white signal: the RMS's standard error is ~1/sqrt(2 * 3500) = 1.2 %;
    # friction and rounding measured 0.5-3 % off the linear model at these arms: 6 % is 5 SE
    assert measured == pytest.approx(predicted, rel=0.06)


@pytest.mark.parametrize(("omega0", "pole"), [(2.53, 10.0), (9.0, 10.0), (30.0, 4.0), (80.0, 25.0)])
def test_the_doubling_sum_is_scipys_lyapunov_solution(omega0: float, pole: float) -> None:
    plant, h = BASE.plant, BASE.run.sample_time
    kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
    outer, inner = outer_discrete(omega0, pole, h, "emulation"), inner_discrete(95.0, plant.A, plant.B, h, "emulation")
    F = full_loop_matrix(outer, inner, omega0=omega0, A=plant.A, B=plant.B, kc=kc, h=h)
    G = np.random.default_rng(0).standard_normal((7, 2))
    Q = G @ G.T
    ours, scipys = lyapunov_sum(F, Q), solve_discrete_lyapunov(F, Q, method="bilinear")
    # both are exact up to rounding: the sum's tail is below 1e-12 of its terms, scipy's solve is
    # backward stable; 1e-7 of the largest entry leaves room for the states' 1e6 spread of scales
    np.testing.assert_allclose(ours, scipys, atol=1e-7 * np.abs(scipys).max())


def test_an_unstable_loop_has_no_finite_noise_voltage() -> None:
    # a pole outside the unit circle: the sum diverges, and must not return a number
    F = np.diag([1.01, 0.5])
    assert np.isinf(lyapunov_sum(F, np.eye(2))).all()


def test_an_unstable_design_has_an_infinite_noise_voltage() -> None:
    """An unstable loop has no stationary voltage; it must read as infinitely loud, never as 0 V (inf x 0)."""
    plant, h = BASE.plant, BASE.run.sample_time
    kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
    for omega0, stable in ((300.0, True), (1200.0, False)):  # emulation; omega0 Ts = 0.6 and 2.4 rad
        outer = outer_discrete(omega0, 10.0, h, "emulation")
        inner = inner_discrete(95.0, plant.A, plant.B, h, "emulation")
        F = full_loop_matrix(outer, inner, omega0=omega0, A=plant.A, B=plant.B, kc=kc, h=h)
        assert (np.abs(np.linalg.eigvals(F)).max() < 1.0) == stable  # the premise, from the eigenvalues
        assert np.isfinite(noise_voltage_rms(BASE, omega0, 10.0)) == stable


def test_the_limit_takes_the_fastest_pole_within_the_bound() -> None:
    cfg = BASE  # max_noise_voltage 2.5 V by default
    bound = cfg.controller.max_noise_voltage
    choice = outer_choice(cfg, 2.53)
    assert choice.limited and choice.bound_met and choice.pole < cfg.controller.outer_pole
    assert noise_voltage_rms(cfg, 2.53, choice.pole) <= bound
    # the search's bracket is POLE_RESOLUTION wide: a pole faster by twice that is above the bound
    assert noise_voltage_rms(cfg, 2.53, choice.pole * (1.0 + 2 * POLE_RESOLUTION)) > bound
    # an arm the set pole already keeps below the bound keeps it
    assert outer_choice(cfg, 15.2).pole == cfg.controller.outer_pole
    off = apply_overrides(cfg, {"controller.max_noise_voltage": 0.0})
    assert tuned_outer_pole(off, 2.53) == off.controller.outer_pole


def test_out_of_reach_the_pole_comes_within_ten_percent_of_the_floor() -> None:
    loud = apply_overrides(BASE, {"sensors.torque_noise_std": 1e-4})  # the range's top, 10x the default
    choice = outer_choice(loud, 2.53)
    assert choice.limited and not choice.bound_met
    floor = noise_voltage_rms(loud, 2.53, 0.05 * loud.controller.outer_pole)
    assert floor < choice.noise_voltage <= 1.1 * floor
    # where a slower pole does not lower it (a stiff arm: g1 is about -1 already), the set pole stays
    stiff = outer_choice(loud, 80.0)
    assert not stiff.limited and not stiff.bound_met and stiff.pole == loud.controller.outer_pole


def test_the_softest_arm_is_not_driven_bang_bang() -> None:
    """On main: +-10 V in 49 % of the samples from 2 s on, the tip held to 0.4 mrad RMS."""
    cfg = apply_overrides(_known_loop(2.53), {"trajectory.amplitude": 1.0, "run.duration": 6.0})
    r = simulate(cfg, seed=0)
    c = r.columns
    rest = c["t"] >= 2.0
    saturated = float(np.mean(np.abs(c["u"][rest]) >= cfg.plant.voltage_limit))
    assert saturated == 0.0
    poles = r.summary["closed_loop_poles"]
    assert poles["noise_limited"] and poles["noise_bound_met"]
    assert -poles["designed"]["outer"] == pytest.approx(outer_choice(cfg, cfg.plant.omega0).pole)
    # and the tip is held better, not worse: main's bang-bang left 0.23 mrad RMS at rest (0.34 over the
    # move); the slower, quiet loop 0.022 mrad (0.012). 0.1 mrad: 4.5x this run's, 2.3x below main's
    err = c["theta_t_true"][rest] - c["theta_t_ref"][rest]
    assert float(np.sqrt(np.mean(err**2))) < 1e-4


def test_an_identification_retunes_to_the_pole_the_noise_allows() -> None:
    """Guess 9 on the 1 kg arm: the retune to the identified ~2.53 rad/s lowers the outer pole with it."""
    cfg = apply_overrides(BASE, {"plant.tip_mass": 1.0, "run.duration": 3.0, "run.known_shadow_max": 0.0})
    r = simulate(cfg, seed=0)
    w = r.summary["omega0_final"]
    assert w == pytest.approx(cfg.plant.omega0, rel=0.02)
    assert -r.summary["closed_loop_poles"]["designed"]["outer"] == pytest.approx(tuned_outer_pole(cfg, w))
    assert tuned_outer_pole(cfg, w) < 0.5 * cfg.controller.outer_pole


def test_a_change_of_the_bound_during_a_run_retunes() -> None:
    cfg = apply_overrides(BASE, {"plant.tip_mass": 1.0, "controller.omega0_initial": 2.53, "controller.adapt": False})
    session = RunSession(cfg, seed=0)
    for _ in range(50):
        session.step()
    assert session.controller.closed_loop_poles()["noise_limited"]
    session.update_params({"controller.max_noise_voltage": 0.0})
    for _ in range(2):  # the retune applies at the next sample's law
        session.step()
    assert session.controller.closed_loop_poles()["designed"]["outer"] == -cfg.controller.outer_pole


@pytest.mark.parametrize("noise", [1.0, 2.0])
def test_the_tables_pole_is_the_searched_one(noise: float) -> None:
    """The retune's pole comes from a table over the band (a retune is inside a control period); against
    the search itself at 80 omega0 between the table's points."""
    cfg = apply_overrides(BASE, {"sensors.torque_noise_std": noise * BASE.sensors.torque_noise_std})
    bound = cfg.controller.max_noise_voltage
    for w in np.geomspace(2.5, 80.0, 80).tolist():
        exact, pole = solve_outer_pole(cfg, w), tuned_outer_pole(cfg, w)
        if exact.bound_met:
            assert noise_voltage_rms(cfg, w, pole) <= bound * (1.0 + TABLE_TOLERANCE), w
        # the limited pole is nearly proportional to omega0 (log-log linear): measured within 1 % of the
        # search's at 1x and 2x noise, the worst at the kink where the limit starts to act
        assert pole == pytest.approx(exact.pole, rel=0.01), w


def test_a_shipped_plan_spares_the_loop_building_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """A run and a mid-run change of what chooses the pole each need a plan with the config's table; the
    server prepares them outside the loop process and ships them (server/lab/core.py). Given them, neither
    the start nor the change evaluates the noise model."""
    from flexarm_core.control import noise_voltage, tuning
    from flexarm_core.control.plan import plan_change, prepare_run

    cfg = apply_overrides(BASE, {"plant.tip_mass": 1.0, "controller.omega0_initial": 2.53, "controller.adapt": False})
    new = apply_overrides(cfg, {"controller.outer_pole": 9.0})
    plan = prepare_run(cfg)  # "the other process"
    changed = plan_change(plan, new)
    assert plan.pole_table is not None and changed.pole_table is not None and changed.pole_table.serves(new)
    evaluations: list[float] = []
    model = noise_voltage._rms

    def counted(omega0: float, *args: object) -> float:
        evaluations.append(omega0)
        return model(omega0, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(noise_voltage, "_rms", counted)
    session = RunSession(cfg, seed=0, plan=plan)
    session.step()
    session.update_params({"controller.outer_pole": 9.0}, plan=changed)
    for _ in range(3):
        session.step()
    assert evaluations == []  # no evaluation of the noise model in the loop
    assert session.controller.design[0] == tuning.outer_design(new, 2.53, changed.pole_table)
    assert tuning.tuned_outer_pole(new, 2.53, changed.pole_table) < 9.0  # the table's pole: still limited here
    with pytest.raises(ValueError, match="another configuration"):  # the old plan does not serve the change
        session.update_params({"controller.outer_pole": 9.5}, plan=changed)

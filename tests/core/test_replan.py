"""Re-planning a move at an omega0 update (flexarm_core/replan.py): the join, the state it starts from, the cost."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BPoly

from flexarm_core import Config, RunSession, apply_overrides
from flexarm_core import tip_mass_from_omega0 as tip_mass
from flexarm_core.batch import run_batch
from flexarm_core.from_request import abs_error_integral, requested_reference
from flexarm_core.replan import Join

#: the move at once (no hold), guess 9 rad/s on a 22 rad/s arm: the guess's error builds until the update
BASE = {"trajectory.hold_probe": 0.0, "plant.tip_mass": tip_mass(22.0), "run.known_shadow_max": 0.0}
ON = {"controller.replan": True, "controller.provisional_start": 0.12}


def test_join_is_scipy_hermite_interpolant() -> None:
    # the degree-9 polynomial with derivatives 0..4 given at t0 and zero at t0 + T is unique: scipy's
    # Bernstein-basis construction from the same derivatives is an independent route to it
    t0, length = 0.3, 0.08
    offsets = (0.012, -0.35, 4.0, -150.0, 2.0e4)
    join = Join(t0, length, offsets)
    ref = BPoly.from_derivatives([t0, t0 + length], [list(offsets), [0.0] * 5])
    for t in np.linspace(t0, t0 + length * (1.0 - 1e-9), 17):
        got = join.evaluate(float(t))
        for k in range(5):
            want = float(ref.derivative(k)(t)) if k else float(ref(t))
            # 1e-9 of the largest derivative-k value on the join: the 10x10 inverse and Horner in float64
            scale = max(abs(float(ref.derivative(k)(s)) if k else float(ref(s)))
                        for s in np.linspace(t0, t0 + length, 50))  # fmt: skip
            assert got[k] == pytest.approx(want, abs=1e-9 * scale), (t, k)
    assert join.evaluate(t0 + length) == (0.0, 0.0, 0.0, 0.0, 0.0)


def _step_to_first_join(cfg: Config) -> tuple[RunSession, list[float]]:
    """Step until the first re-plan; the plant's state (theta_m, omega_m, theta_t, omega_t) at its sample."""
    s = RunSession(cfg, seed=0)
    rp = s.controller.replanner
    assert rp is not None
    while not rp.joins:
        x = list(s.backend.plant.x)  # the state the sample is read from
        s.step()
    return s, x


def test_replan_starts_from_the_arm_and_keeps_theta_m_ref_on_the_motor() -> None:
    # noise-free sensors: the arm's state in tip derivatives is what the re-plan starts from, so the tip is on
    # its (new) reference at the switch and theta_m* (23) = theta_m: theta_m_ref continues from the motor itself
    quiet = {**BASE, **ON, "sensors.torque_noise_std": 0.0, "sensors.encoder_resolution": 0.0}
    s, x = _step_to_first_join(apply_overrides(Config(), quiet))
    out, join = s.controller.out, s.controller.replanner.joins[0]  # type: ignore[union-attr]
    nominal = s.controller.reference.evaluate(out.t)[0]
    assert abs(x[2] - nominal) > 2e-3, "the guess built an error to re-plan from"
    # the integrals of Gamma_coup times the omega0^2 in use, their start fitted to the measured tip: off the
    # true tip by less than the estimate's own error (0.2 % at 0.12 s noise-free) scales the tip by
    w, truth = s.controller.omega0, s.config.plant.omega0
    scaled = abs(x[2]) * abs((w / truth) ** 2 - 1.0)
    assert scaled > 1e-5, "an estimate, not the truth"
    assert abs(out.theta_t_ref - x[2]) < scaled
    # theta_m* = theta_t_ref + (n/c) Gamma_coup is off the motor by the tip's estimate error e, and the outer
    # law adds g1 e (its state x re-initialised to 0): theta_m_ref - theta_m = (1 + g1) e, to rounding
    e = out.theta_t_ref - x[2]
    g1 = s.controller.outer.coefs.d
    assert out.theta_m_ref - x[0] == pytest.approx((1.0 + g1) * e, abs=1e-9)
    assert join["offset"] == pytest.approx(out.theta_t_ref - nominal, abs=1e-12)
    # with the true omega0 the same integrals and fit give the plant's own tip angle and speed: the link (1)
    # integrated from the fitted start; 5e-7 rad, 1e-5 rad/s: the trapezoid on a Gamma_coup curved between
    # samples (measured 1e-7 rad, 3e-6 rad/s)
    rp, plant = s.controller.replanner, s.config.plant
    assert rp is not None
    k = truth**2 * plant.gear_ratio / plant.stiffness
    angle0, speed0, rms = rp._initial_state(k)
    assert rms < 1e-6  # noise-free: the line fits to the trapezoid's error
    tau = out.t - rp._t_start
    assert angle0 + speed0 * tau + k * rp.i2 == pytest.approx(x[2], abs=5e-7)
    assert speed0 + k * rp.i1 == pytest.approx(x[3], abs=1e-5)


def test_without_replan_the_tip_stays_off_its_reference_at_the_update() -> None:
    # the retune alone (bumpless reinit) keeps theta_m_ref continuous but leaves the tip's error to the outer loop
    quiet = {**BASE, "sensors.torque_noise_std": 0.0, "sensors.encoder_resolution": 0.0}
    s = RunSession(apply_overrides(Config(), quiet), seed=0)
    while not any(e["type"] == "omega0_update" for e in s.controller.events):
        x = list(s.backend.plant.x)
        s.step()
    assert abs(s.controller.out.theta_t_ref - x[2]) > 2e-3


def _from_request(cfg: Config) -> float:
    s = RunSession(cfg, seed=0)
    while not s.done:
        s.step()
    c = s.result().columns
    t = c["t"]
    req = requested_reference(cfg.trajectory, t)
    return abs_error_integral(t, c["theta_t_true"], req, t_request=0.0, sample_time=cfg.run.sample_time)


def test_replanned_move_arrives_within_5x_the_known_loop() -> None:
    # the cost of not knowing omega0 counted from the request: the known loop (truth from the start, adapt off)
    # against the early update alone (the error recovered at the outer pole) and with the re-plan, over the
    # bench's 4 s from the request (bench/first_move_request.py)
    short = apply_overrides(Config(), {**BASE, "run.duration": 4.0})
    known = _from_request(apply_overrides(short, {"controller.omega0_initial": 22.0, "controller.adapt": False}))
    early = _from_request(short)
    replanned = _from_request(apply_overrides(short, ON))
    assert early > 10.0 * known, (early, known)
    assert replanned < 5.0 * known, (replanned, known)


def test_batch_engine_refuses_replan() -> None:
    cfg = apply_overrides(Config(), {**BASE, "controller.replan": True, "run.duration": 0.1})
    with pytest.raises(ValueError, match=r"controller\.replan"):
        run_batch([cfg], [0])

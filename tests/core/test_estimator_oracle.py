"""The algebraic estimator (10)-(16) against a known answer: noise-free, it returns the true omega0.

The identity behind (11) is exact in continuous time for any initial state, so
noise-free the only error left is the trapezoidal integration of the samples.
Its leading term is known in closed form (Euler-Maclaurin: the trapezoid rule
on a grid h overestimates int_0^t f by (h^2/12) (f'(t) - f'(0))). Carried through
(11) that gives, with tau the time since the restart::

    n_e error = -(h^2/12) tau (4 xi'(tau) + 2 xi'(0))     (a constant part of xi cancels)
    d_e error = +(h^2/6) tau^2 Gamma(tau)

and the relative error of omega0 is half the filtered relative error of the
quotient, (F err_n)/(F n_e) - (F err_d)/(F d_e). The oracle computes that prediction from the plant's TRUE velocities
and torque (not from the estimator), filters it with scipy's own ZOH
discretisation of F(s), and demands that the estimator's error equals it up to
the terms the linearisation drops. METHOD-NOTES' ``(omega0 Ts)^2/12`` is the size
of this term for a pure oscillation at omega0; motor motion (initial velocity,
the voltage drive) makes it larger early in a window, and the prediction
covers that too.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.integrate import cumulative_trapezoid

from flexarm_core import Config, RunSession, apply_overrides, tip_mass_from_omega0
from flexarm_core.arm.plant import ArmPlant
from flexarm_core.config.scenarios import PAPER_SCHEDULE
from flexarm_core.identify.acceptance import omega0_band
from flexarm_core.identify.estimator import AlgebraicEstimator, EstimatorStatus
from tests.mechanisms_on import with_mechanisms

TS = 2e-3  # s, the paper's sample time


@dataclasses.dataclass
class Window:
    tau: np.ndarray  # (n,) s since the restart
    estimate: np.ndarray  # (n,) rad/s, NaN while not ready
    status: list[str]
    predicted_error: np.ndarray  # (n,) relative error of omega0 predicted from the trapezoid's leading term


def _open_loop_window(
    *,
    omega0: float,
    coulomb: float,
    seed: int,
    restart_time: float,
    wn: float = 30.0,
    zeta: float = 1.0,
    length: float = 0.6,
) -> Window:
    """Drive the noise-free arm from a random state with a random multi-sine voltage; restart at ``restart_time``."""
    rng = np.random.default_rng(seed)
    base = Config()
    plant = dataclasses.replace(base.plant, tip_mass=tip_mass_from_omega0(omega0), coulomb_torque=coulomb)
    arm = ArmPlant(plant, sample_time=TS)
    theta = rng.uniform(-1.0, 1.0)
    arm.x = [theta, rng.uniform(-2.0, 2.0), theta + rng.uniform(-0.05, 0.05), rng.uniform(-2.0, 2.0)]
    arm.stuck = False
    # Delta 10 s and no early update: the estimator runs the whole window (its math, not its acceptance, is tested)
    params = dataclasses.replace(base.estimator, filter_wn=wn, filter_zeta=zeta, delta=10.0, early_update=False)
    band = omega0_band(stiffness=plant.stiffness, length=plant.length)
    est = AlgebraicEstimator(params, stiffness=plant.stiffness, gear_ratio=plant.gear_ratio, sample_time=TS, band=band)
    amp, freq, phase = rng.uniform(-3.0, 3.0, 3), rng.uniform(1.0, 20.0, 3), rng.uniform(0.0, 2 * np.pi, 3)
    k0 = round(restart_time / TS)
    n = round(length / TS)
    states, estimates, status = [], [], []
    for k in range(k0 + n):
        t = k * TS
        if k == k0:
            est.restart(t)  # mid-motion: the estimator has been running on the earlier samples
        est.update(t, arm.x[0], arm.coupling_torque)
        if k >= k0:
            states.append([*arm.x, arm.coupling_torque])
            estimates.append(est.estimate)
            status.append(est.status.value)
        arm.step(float(np.sum(amp * np.sin(freq * t + phase))))
    x = np.array(states)
    tau = np.arange(n) * TS
    omega_t, gamma = x[:, 3], x[:, 4]
    d_e = cumulative_trapezoid(cumulative_trapezoid(tau**2 * gamma, tau, initial=0.0), tau, initial=0.0)
    err_n = TS**2 / 12.0 * tau * (4.0 * omega_t + 2.0 * omega_t[0])
    err_d = TS**2 / 6.0 * tau**2 * gamma
    f_ss = (np.array([[0.0, 1.0], [-(wn**2), -2.0 * zeta * wn]]), np.array([[0.0], [wn**2]]), np.eye(1, 2), 0.0)
    fz = signal.cont2discrete(f_ss, TS, method="zoh")  # F(s) of (14), sampled with its input held

    def filt(u: np.ndarray) -> np.ndarray:
        return signal.dlsim(fz, u)[1].ravel()

    w2_n_over_c = omega0**2 * plant.gear_ratio / plant.stiffness
    with np.errstate(divide="ignore", invalid="ignore"):
        f_d = filt(d_e)
        predicted = -0.5 * (filt(err_n) / (w2_n_over_c * f_d) + filt(err_d) / f_d)
    return Window(tau, np.array(estimates), status, predicted)


def _check_against_trapezoid(w: Window, omega0: float) -> float:
    ready = np.array([s == EstimatorStatus.READY.value for s in w.status])
    assert ready.sum() > 0.5 * ready.size, "the estimator should be ready for most of a 0.6 s window"
    err = w.estimate[ready] / omega0 - 1.0
    pred = w.predicted_error[ready]
    # The prediction is first order: sqrt(1 + x) = 1 + x/2 - x^2/8 and 1/(1 + y) = 1 - y + y^2 drop
    # terms of order err^2 (coefficient about 1): 2 pred^2 leaves a factor 2 of margin. The terms
    # of the expansion after the leading one are smaller by about (w Ts)^2, w the fastest content
    # of the signals (omega0 up to 30 rad/s, F up to 200 rad/s): 0.4 % to a few %; measured <= 2 %
    # over 300 random windows, so 3 %. They need not vanish where pred crosses zero, so the 3 % is
    # of the local error scale: max |pred| within +-10 samples (20 ms, under F's time constant).
    # A real defect (a sample of misalignment, a wrong factor) is O(Ts) or O(1), far above this.
    local = np.max(np.lib.stride_tricks.sliding_window_view(np.pad(np.abs(pred), 10, mode="edge"), 21), axis=1)
    bound = 2.0 * pred**2 + 0.03 * local + 1e-9
    assert np.all(np.abs(err - pred) <= bound), float(np.max(np.abs(err - pred) - bound))
    return float(np.max(np.abs(err)))


@settings(max_examples=40, deadline=None)
@given(
    omega0=st.floats(8.0, 30.0),
    coulomb=st.sampled_from([0.0, 5e-3, 2e-2]),
    seed=st.integers(0, 2**32 - 1),
    restart_time=st.floats(0.0, 1.0),
)
def test_error_is_the_trapezoid_error(omega0: float, coulomb: float, seed: int, restart_time: float) -> None:
    """Random initial state, random restart instant, any payload, with and without Coulomb friction."""
    _check_against_trapezoid(
        _open_loop_window(omega0=omega0, coulomb=coulomb, seed=seed, restart_time=restart_time), omega0
    )


@settings(max_examples=25, deadline=None)
@given(
    omega0=st.floats(8.0, 30.0),
    wn=st.floats(5.0, 200.0),
    zeta=st.floats(0.3, 3.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_invariant_to_the_filter(omega0: float, wn: float, zeta: float, seed: int) -> None:
    """F(s) scales numerator and denominator alike: whatever (wn, zeta), only the integration error remains."""
    _check_against_trapezoid(
        _open_loop_window(omega0=omega0, coulomb=0.0, seed=seed, restart_time=0.3, wn=wn, zeta=zeta), omega0
    )


def _noise_free(overrides: dict[str, object]) -> Config:
    return apply_overrides(
        Config(),
        # the paper's schedule: the value frozen at Delta, the moment the tolerances below were set for
        {**PAPER_SCHEDULE, "sensors.torque_noise_std": 0.0, "sensors.encoder_resolution": 0.0,
         "controller.adapt": False, **overrides},
    )


def _closed_loop_estimate(config: Config, *, restart_time: float, seed: int = 0) -> float:
    session = RunSession(config, seed=seed)
    n_restart = round(restart_time / config.run.sample_time)
    while not session.done:
        if session.steps == n_restart and n_restart:
            session.reidentify()
        session.step()
    ident = session.controller.identifications[-1]
    assert ident.omega0_estimate is not None
    return ident.omega0_estimate


@settings(max_examples=20, deadline=None)
@given(
    omega0=st.floats(8.0, 30.0),
    coulomb=st.sampled_from([0.0, 5e-3]),
    restart_time=st.sampled_from([0.0, 0.31, 0.77, 1.23]),
    wn=st.sampled_from([15.0, 30.0, 60.0]),
    zeta=st.sampled_from([0.7, 1.0, 2.0]),
)
def test_closed_loop_frozen_value(omega0: float, coulomb: float, restart_time: float, wn: float, zeta: float) -> None:
    """In the loop it is used in (the 1 rad move, omega0 guessed 9), the value latched at Delta is the truth.

    The trapezoid term is of the size METHOD-NOTES gives, (omega0 Ts)^2/12 on omega0^2 (3e-4 at
    30 rad/s) when the window starts from rest; a restart mid-motion adds the tau xi'(0) term
    (module docstring), and near a sign change of d_f the CONDITIONING rule admits up to
    1/0.1 = 10x amplification: 10 * 3e-4, halved for omega0, is 1.5e-3; 2e-3 rounds it up.
    Measured: <= 6e-5 from rest, <= 2.5e-4 for mid-motion restarts with a slow filter.
    """
    cfg = _noise_free(
        {
            "plant.tip_mass": tip_mass_from_omega0(omega0),
            "plant.coulomb_torque": coulomb,
            "estimator.filter_wn": wn,
            "estimator.filter_zeta": zeta,
            "run.duration": restart_time + 0.52,
            # The restart at 1.23 s comes after the move, when only a ~1e-8 N m ripple is left: the
            # formula is still exact noise-free (what this test checks), but the excitation guard
            # rightly refuses such a window; it is tested on its own below.
            "estimator.min_excitation": 0.0,
        }
    )
    estimate = _closed_loop_estimate(cfg, restart_time=restart_time)
    assert abs(estimate / omega0 - 1.0) <= 2e-3


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    stiffness=st.floats(0.5, 8.0),
    length=st.floats(0.3, 1.0),
    noise=st.sampled_from([0.0, 1e-5, 1e-4, 1e-3]),
    early=st.booleans(),
)
def test_never_implausible(seed: int, stiffness: float, length: float, noise: float, early: bool) -> None:
    """Whatever the noise and plant: ready/frozen means a finite omega0 in the band the tip-mass range gives."""
    cfg = apply_overrides(
        Config(),
        {
            "plant.stiffness": stiffness,
            "plant.length": length,
            "estimator.early_update": early,
            "sensors.torque_noise_std": noise,
            "run.duration": 1.2,
        },
    )
    session = RunSession(cfg, seed=seed)
    lo, hi = omega0_band(stiffness=stiffness, length=length)
    while not session.done:
        out = session.step()
        if out.estimator_status in ("ready", "frozen"):
            assert math.isfinite(out.omega0_estimate) and lo <= out.omega0_estimate <= hi, out
        # The controller is never handed anything else: its omega0 is the guess or a plausible estimate.
        assert out.omega0_used == cfg.controller.omega0_initial or lo <= out.omega0_used <= hi


def test_identification_at_rest_is_refused_and_the_last_omega0_kept() -> None:
    """A re-identification commanded while the arm rests (default noise) must not hand the
    controller a noise-driven omega0 (without the guard it accepted ~24 rad/s for a true 15.2)."""
    cfg = apply_overrides(with_mechanisms("paper-exp1"), {"run.duration": 2.5})
    session = RunSession(cfg, seed=4)
    while session.t < 1.6:  # the move ends at 1 s; the first identification froze at 0.5 s
        session.step()
    before = session.controller.omega0
    session.reidentify()
    while not session.done:
        session.step()
    ident = session.controller.identifications[-1]
    assert ident.reason == "command"
    assert ident.omega0_estimate is None and not ident.accepted
    assert ident.failure is not None and "insufficient excitation" in ident.failure
    assert session.controller.omega0 == before
    assert session.out.estimator_status == "failed"
    assert any(e.type == "identification_failed" for e in session.controller.events)

"""The paper's presets run the paper's method exactly: an oracle written from its equations, sample for sample.

The oracle below shares no code with flexarm_core. It takes what the controller of a
``paper-exp1`` / ``paper-exp2`` run saw (the recorded encoder angle theta_m and the strain
gauge's coupling torque Gamma_coup, at the recorded sample times) and recomputes from them, with
the paper's equations and the corrections of METHOD-NOTES:

- the estimator (10)-(16): ``xi = theta_m - (n/c) Gamma_coup``, ``n_e = t^2 xi - 4 int s xi +
  2 int int xi``, ``d_e = int int s^2 Gamma_coup``, both through F(s) = wn^2/(s^2 + 2 zeta wn s
  + wn^2), ``omega0^2 = (c/n) F n_e / F d_e`` (the factor c/n that (16) drops). The integrals
  are the trapezoidal rule on the samples, as the product documents (flexarm_core/identify/estimator.py:
  "the integrals are trapezoidal on the samples"; scipy's ``cumulative_trapezoid`` here), and F
  is its zero-order-hold discretisation (the input held over each sample, its output at a sample
  the state before that sample's input: a strictly proper sampled system, scipy's ``dlsim``);
- the update at Delta: the quotient at the first sample at or after Delta is taken as it is and
  the controller uses it from that sample on, its outer gains swapped raw (the paper's: the
  filter state ``x`` of ``1/(s + g2)`` kept, g2 = 3a does not depend on omega0);
- the two-stage GPI (39)-(44): outer (28) ``(g1 s + g0)/(s + g2)`` by (31)-(32), inner (35)
  ``(a2 s^2 + a1 s + a0)/(s (s + a3))`` by (37)-(38), each discretised by ZOH emulation with
  scipy's ``cont2discrete`` from the continuous transfer function (the product's default
  ``controller.discretisation = emulation``); feedforward (23), (36) from the degree-9
  rest-to-rest reference (METHOD-NOTES), compensation (18) and the +-10 V saturation.

It then demands the run's estimate, voltage u and theta_m_ref to equal the oracle's within 1e-9
of each signal's range over the run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.integrate import cumulative_trapezoid
from scipy.signal import cont2discrete, dlsim, tf2ss

from flexarm_core import Config, scenario_config, simulate

# The product and the oracle evaluate the same real-number formulas in a different order (scipy's
# canonical state-space realisations against the product's partial fractions, cumulative sums against
# running ones): they differ by round-off, ~1e-13 of a signal's range measured; 1e-9 is the bar.
TOLERANCE = 1e-9
SEEDS = (0, 1)


def reference(t: np.ndarray, *, amplitude: float, move_time: float, start: float) -> list[np.ndarray]:
    """theta_t* and its derivatives 1..4 of one rest-to-rest move: 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8
    + 70 tau^9 (METHOD-NOTES: 8 boundary conditions), held at its ends."""
    p = Polynomial([0, 0, 0, 0, 0, 126.0, -420.0, 540.0, -315.0, 70.0])
    tau = np.clip((t - start) / move_time, 0.0, 1.0)
    moving = (tau > 0.0) & (tau < 1.0)
    out = [amplitude * p(tau)]
    for k in range(1, 5):
        out.append(np.where(moving, amplitude * p.deriv(k)(tau) / move_time**k, 0.0))
    return out


def zoh_ss(num: list[float], den: list[float], h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ZOH discretisation of num/den (highest power first) over ``h`` [s], as a state-space (Ad, Bd, Cd, Dd)."""
    ad, bd, cd, dd, _ = cont2discrete(tf2ss(num, den), h, method="zoh")
    return ad, bd, cd, dd


def paper_loop(t: np.ndarray, theta_m: np.ndarray, gamma: np.ndarray, cfg: Config) -> dict[str, np.ndarray]:
    """The paper's estimator and adaptive GPI on the measured signals (module docstring); arrays (N,)."""
    plant, est, ctl = cfg.plant, cfg.estimator, cfg.controller
    h = cfg.run.sample_time
    c, n, k_t = plant.stiffness, plant.gear_ratio, plant.torque_constant
    A = k_t / (n * plant.motor_inertia)  # (21), link side (METHOD-NOTES)
    B = plant.viscous_friction / plant.motor_inertia

    # estimator (10)-(16), t since the (only) start at t = 0
    xi = theta_m - (n / c) * gamma
    i_sxi = cumulative_trapezoid(t * xi, t, initial=0.0)
    i_xi = cumulative_trapezoid(xi, t, initial=0.0)
    ii_xi = cumulative_trapezoid(i_xi, t, initial=0.0)
    n_e = t * t * xi - 4.0 * i_sxi + 2.0 * ii_xi
    d_e = cumulative_trapezoid(cumulative_trapezoid(t * t * gamma, t, initial=0.0), t, initial=0.0)
    wn, zeta = est.filter_wn, est.filter_zeta
    F = (*zoh_ss([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn], h), h)
    n_f = dlsim(F, n_e, t=t)[1][:, 0]
    d_f = dlsim(F, d_e, t=t)[1][:, 0]
    num, den = (c / n) * n_f, d_f
    with np.errstate(divide="ignore", invalid="ignore"):
        quotient = num / den
    k_delta = int(np.flatnonzero(t >= est.delta - 1e-9 * h)[0])
    omega0_hat = math.sqrt(quotient[k_delta])

    # GPI design (31)-(32), (37)-(38)
    a, p = ctl.outer_pole, ctl.inner_pole

    def outer(omega0: float) -> tuple[np.ndarray, ...]:
        g2, g1, g0 = 3.0 * a, 3.0 * a * a / omega0**2 - 1.0, a**3 / omega0**2 - 3.0 * a
        return zoh_ss([g1, g0], [1.0, g2], h)

    a3 = 4.0 * p - B
    inner = zoh_ss([(6.0 * p * p - a3 * B) / A, 4.0 * p**3 / A, p**4 / A], [1.0, a3, 0.0], h)

    r0, r1, r2, r3, r4 = reference(t, amplitude=cfg.trajectory.amplitude, move_time=cfg.trajectory.move_time,
                                   start=cfg.trajectory.start_time)  # fmt: skip
    theta_t = xi  # (30)
    x_o = np.zeros(1)
    x_i = np.zeros(2)
    u = np.empty_like(t)
    theta_m_ref = np.empty_like(t)
    omega0 = ctl.omega0_initial
    Ao, Bo, Co, Do = outer(omega0)
    Ai, Bi, Ci, Di = inner
    for k in range(t.size):
        if k == k_delta:  # the update at Delta: gains swapped, the state x kept
            omega0 = omega0_hat
            Ao, Bo, Co, Do = outer(omega0)
        e_o = r0[k] - theta_t[k]
        theta_m_star = r2[k] / omega0**2 + r0[k]  # (23)
        theta_m_ref[k] = theta_m_star + float((Co @ x_o)[0] + Do[0, 0] * e_o)  # (28)
        x_o = Ao @ x_o + Bo[:, 0] * e_o
        u_star = (r4[k] / omega0**2 + r2[k]) / A + (B / A) * (r3[k] / omega0**2 + r1[k])  # (36)
        e_i = theta_m_ref[k] - theta_m[k]
        u_c = u_star + float((Ci @ x_i)[0] + Di[0, 0] * e_i)  # (35)
        x_i = Ai @ x_i + Bi[:, 0] * e_i
        u[k] = np.clip(u_c + gamma[k] / k_t, -plant.voltage_limit, plant.voltage_limit)  # (18), saturation
    estimate = np.full_like(t, np.nan)
    running = (t >= est.min_time) & (t < t[k_delta])
    with np.errstate(invalid="ignore"):
        estimate[running] = np.sqrt(np.where(quotient[running] > 0.0, quotient[running], np.nan))
    estimate[k_delta:] = omega0_hat
    return {"u": u, "theta_m_ref": theta_m_ref, "estimate": estimate, "num": num, "den": den,
            "theta_t_ref": r0, "omega0_hat": np.array(omega0_hat)}  # fmt: skip


def _assert_within_range(name: str, got: np.ndarray, want: np.ndarray) -> float:
    both = np.isfinite(want)
    assert np.array_equal(np.isfinite(got), both), f"{name}: NaN where the oracle has none (or the reverse)"
    span = float(np.ptp(want[both]))
    worst = float(np.max(np.abs(got[both] - want[both]))) / span
    assert worst <= TOLERANCE, f"{name}: off by {worst:.3g} of its range {span:.4g}"
    return worst


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", ["paper-exp1", "paper-exp2"])
def test_paper_preset_is_the_papers_equations(name: str, seed: int) -> None:
    cfg = scenario_config(name)
    run = simulate(cfg, seed=seed)
    col = run.columns
    oracle = paper_loop(col["t"], col["theta_m"], col["gamma_coup"], cfg)
    _assert_within_range("theta_t_ref", col["theta_t_ref"], oracle["theta_t_ref"])
    for ours, theirs in (("estimator_num", "num"), ("estimator_den", "den")):
        identifying = np.isfinite(col[ours])  # recorded while the identification runs: up to Delta
        _assert_within_range(ours, col[ours][identifying], oracle[theirs][identifying])
    _assert_within_range("omega0_estimate", col["omega0_estimate"], oracle["estimate"])
    _assert_within_range("theta_m_ref", col["theta_m_ref"], oracle["theta_m_ref"])
    _assert_within_range("u", col["u"], oracle["u"])
    # the paper's printed numbers: 15.2 rad/s identified within Delta = 0.5 s (the truth here is 15.2002)
    first = run.summary["identifications"][0]
    assert first["t_update"] == pytest.approx(0.5, abs=1e-12) and first["accepted"]
    assert first["omega0_estimate"] == pytest.approx(float(oracle["omega0_hat"]), rel=TOLERANCE)
    assert round(first["omega0_estimate"], 1) == 15.2

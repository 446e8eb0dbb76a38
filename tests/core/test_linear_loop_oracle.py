"""The linear closed loop (no friction, noise or saturation) against an independent build of the same loop.

The oracle is assembled here from the paper's equations only: the 4-state arm
of eqs (1)-(3) with Table I's constants, the controllers (28) and (35) as
transfer functions, all discretised by scipy's ``cont2discrete(..., 'zoh')``,
closed by hand with the compensation (18) and the feedforward (23), (36);
and the continuous loop closed by python-control's ``interconnect``.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import signal

from flexarm_core import Config, apply_overrides, simulate, tip_mass_from_omega0
from flexarm_core.control.gpi import inner_gains, outer_gains
from flexarm_core.run.controller import AdaptiveController

J, V, K_T, N, C, L = 6.87e-5, 1.041e-3, 0.21, 50.0, 1.6, 0.5  # Table I and Sec. IV
A, B = K_T / (N * J), V / J
TS = 2e-3
AMPLITUDE = 0.2  # rad: small enough that |u| stays far below the 100 V limit set below
P9 = np.array([70.0, -315.0, 540.0, -420.0, 126.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # METHOD-NOTES


def _reference(t: np.ndarray, move_time: float) -> np.ndarray:
    """theta_t* and derivatives 1..4, (5, n), from the degree-9 polynomial (its own tests: test_trajectory)."""
    tau = np.clip(t / move_time, 0.0, 1.0)
    out = [AMPLITUDE * np.polyval(np.polyder(P9, k), tau) / move_time**k for k in range(5)]
    moving = (t > 0.0) & (t < move_time)
    return np.array([out[0], *[np.where(moving, d, 0.0) for d in out[1:]]])


def _config(omega0: float, move_time: float, duration: float, method: str = "emulation") -> Config:
    return apply_overrides(
        Config(),
        {
            "plant.tip_mass": tip_mass_from_omega0(omega0),
            "plant.coulomb_torque": 0.0,
            "plant.voltage_limit": 100.0,
            "sensors.torque_noise_std": 0.0,
            "sensors.encoder_resolution": 0.0,
            "controller.adapt": False,
            "controller.omega0_initial": omega0,
            "estimator.auto_reidentify": False,
            "trajectory.amplitude": AMPLITUDE,
            "trajectory.move_time": move_time,
            "run.duration": duration,
            "controller.discretisation": method,
        },
    )


def _pole_placed_controllers(omega0: float) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """The pole-placement design's discrete transfer functions as state space (its poles: test_discretisation)."""
    outer, inner = AdaptiveController(_config(omega0, 1.0, 1.0, "pole-placement")).design
    # y = d + c bd/(z - ad); u = d + r1 h/(z - 1) + r2 bd/(z - ad), as gpi.OuterGPI / InnerGPI realise them
    o_num = np.polyadd(outer.d * np.array([1.0, -outer.ad]), [outer.c * outer.bd])
    i_den = np.polymul([1.0, -1.0], [1.0, -inner.ad])
    i_num = np.polyadd(
        np.polyadd(inner.d * i_den, inner.r1 * inner.h * np.array([0.0, 1.0, -inner.ad])),
        inner.r2 * inner.bd * np.array([0.0, 1.0, -1.0]),
    )
    return signal.tf2ss(o_num, [1.0, -outer.ad]), signal.tf2ss(i_num, i_den)


def _discrete_oracle(omega0: float, move_time: float, n: int, method: str = "emulation") -> dict[str, np.ndarray]:
    w2 = omega0**2
    kc = C / (N**2 * J)  # (3) reflected through the gear onto the link-side motor angle
    plant_a = np.array([[0, 1, 0, 0], [-kc, -B, kc, 0], [0, 0, 0, 1], [w2, 0, -w2, 0]], dtype=float)
    plant_b = np.array([[0.0], [A], [0.0], [0.0]])
    phi, gam, *_ = signal.cont2discrete((plant_a, plant_b, np.eye(4), np.zeros((4, 1))), TS, method="zoh")
    og, ig = outer_gains(omega0, 10.0), inner_gains(95.0, A, B)
    ao, bo, co, do, _ = signal.cont2discrete(signal.tf2ss([og.g1, og.g0], [1.0, og.g2]), TS, method="zoh")
    ai, bi, ci, di, _ = signal.cont2discrete(signal.tf2ss([ig.a2, ig.a1, ig.a0], [1.0, ig.a3, 0.0]), TS, method="zoh")
    if method == "pole-placement":
        (ao, bo, co, do), (ai, bi, ci, di) = _pole_placed_controllers(omega0)
    t = np.arange(n) * TS
    r = _reference(t, move_time)
    theta_m_star = r[2] / w2 + r[0]  # (23)
    u_ff = (r[4] / w2 + r[2]) / A + B / A * (r[3] / w2 + r[1])  # (36) with theta_m* of (23)
    x, xo, xi = np.zeros(4), np.zeros(ao.shape[0]), np.zeros(ai.shape[0])
    rec = {k: np.zeros(n) for k in ("theta_m", "theta_t", "u")}
    for k in range(n):
        gamma = C / N * (x[0] - x[2])  # (3)
        theta_t = x[0] - N / C * gamma  # (30)
        eo = r[0, k] - theta_t
        theta_m_ref = theta_m_star[k] + (co @ xo + do[:, 0] * eo)[0]
        ei = theta_m_ref - x[0]
        u = u_ff[k] + (ci @ xi + di[:, 0] * ei)[0] + gamma / K_T  # (35) + (18)
        xo = ao @ xo + bo[:, 0] * eo
        xi = ai @ xi + bi[:, 0] * ei
        rec["theta_m"][k], rec["theta_t"][k], rec["u"][k] = x[0], theta_t, u
        x = phi @ x + gam[:, 0] * u
    return rec


CASES = [(15.2, 1.0), (9.0, 0.6), (30.0, 0.8)]


@pytest.mark.parametrize("method", ["emulation", "pole-placement"])
@pytest.mark.parametrize(("omega0", "move_time"), CASES)
def test_matches_discrete_oracle(omega0: float, move_time: float, method: str) -> None:
    duration = move_time + 0.5
    r = simulate(_config(omega0, move_time, duration, method), seed=0)
    oracle = _discrete_oracle(omega0, move_time, r.columns["t"].size, method)
    assert np.max(np.abs(r.columns["u"])) < 50.0  # far from the 100 V limit: the loop really is linear
    for name in ("theta_t", "theta_m", "u"):
        got, want = r.columns[name], oracle[name]
        scale = np.max(np.abs(want))
        # Same equations, different realisations (partial fractions vs scipy's controllable form,
        # expm per block vs one cont2discrete): only rounding differs. It is amplified by the
        # inner loop's gains (a0 ~ 1.3e6 V/(rad s^2)) and by the near-cancelling compensation;
        # measured gap: 1e-14 of the peak for the angles, 5e-11 for u; 1e-9 of the peak leaves margin.
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * scale, err_msg=name)


def _continuous_loop(omega0: float) -> control.StateSpace:
    og, ig = outer_gains(omega0, 10.0), inner_gains(95.0, A, B)
    # With the compensation (18) the coupling cancels exactly in continuous time: motor (21), link (17).
    motor = control.tf([A], [1.0, B, 0.0], inputs="uc", outputs="thm")
    link = control.tf([omega0**2], [1.0, 0.0, omega0**2], inputs="thm", outputs="tht")
    outer = control.tf([og.g1, og.g0], [1.0, og.g2], inputs="eo", outputs="yo")
    inner = control.tf([ig.a2, ig.a1, ig.a0], [1.0, ig.a3, 0.0], inputs="ei", outputs="yi")
    blocks = [
        control.summing_junction(["r0", "-tht"], "eo"),
        control.summing_junction(["thms", "yo", "-thm"], "ei"),
        control.summing_junction(["uff", "yi"], "uc"),
    ]
    return control.interconnect(
        [control.ss(motor), control.ss(link), control.ss(outer), control.ss(inner), *blocks],
        inputs=["r0", "thms", "uff"],
        outputs=["tht", "thm"],
    )


@pytest.mark.parametrize(("omega0", "move_time"), CASES)
def test_close_to_continuous_loop(omega0: float, move_time: float) -> None:
    duration = move_time + 0.5
    r = simulate(_config(omega0, move_time, duration), seed=0)
    t = np.arange(0.0, duration, TS / 20)  # fine grid: forced_response interpolates inputs linearly
    ref = _reference(t, move_time)
    w2 = omega0**2
    u = np.array([ref[0], ref[2] / w2 + ref[0], (ref[4] / w2 + ref[2]) / A + B / A * (ref[3] / w2 + ref[1])])
    resp = control.forced_response(_continuous_loop(omega0), T=t, U=u)
    tk = r.columns["t"]
    theta_m_star = ref[2] / w2 + ref[0]
    speeds = {"theta_t": np.max(np.abs(ref[1])), "theta_m": np.max(np.abs(np.gradient(theta_m_star, t)))}
    for i, name in enumerate(("theta_t", "theta_m")):
        cont = np.interp(tk, t, resp.outputs[i])
        # The discrete loop acts on samples held for Ts: the hold lags its input by Ts/2 on average,
        # which uncorrected would put the discrete signal Ts/2 * (peak speed) behind the continuous
        # one (0.25 % of the amplitude for the tip in the 1 s move: METHOD-NOTES' "about 0.5 %").
        # The feedback corrects most of it (measured 1/15 to 1/150 of this bound); a wrong gain,
        # a wrong gain, omega0 or feedforward term leaves an O(amplitude) gap.
        assert np.max(np.abs(r.columns[name] - cont)) <= 0.5 * TS * speeds[name], name
    # The continuous loop with exact omega0 and feedforward tracks exactly (zero initial state).
    assert np.max(np.abs(resp.outputs[0] - ref[0])) <= 1e-6 * AMPLITUDE

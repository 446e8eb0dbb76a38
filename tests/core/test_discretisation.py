"""The discrete controllers against the poles they are meant to give (issue 9, finding 8).

The oracle loops are built here from the paper's plant equations only:
scipy's ``cont2discrete(..., 'zoh')`` of the motor (21), of the link (17) and
of the 4-state arm (1)-(3), closed with the controllers' discrete transfer
functions (from the realised coefficients, not from the design's targets) by
python-control. ``pole-placement`` must put the inner loop's four poles at
``exp(-p Ts)`` and the outer loop's three at ``exp(-a Ts)``; ``emulation``
must give what cont2discrete of the continuous controllers gives, which is
not the design (-28 +/- 28j, -120 +/- 185j instead of -95 at Ts = 2 ms).
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from flexarm_core import Config, apply_overrides, scenario_config, simulate
from flexarm_core.control.gpi import InnerDiscrete, OuterDiscrete, inner_gains, outer_gains
from flexarm_core.run.controller import AdaptiveController

J, V, K_T, N, C = 6.87e-5, 1.041e-3, 0.21, 50.0, 1.6  # Table I and Sec. IV
A, B = K_T / (N * J), V / J
KC = C / (N**2 * J)
TS = 2e-3
EPS = np.finfo(float).eps


def _controller(config: Config, omega0: float) -> AdaptiveController:
    c = AdaptiveController(config)
    c.set_omega0(omega0, t=0.0, reason="test")
    return c


def _config(method: str, **extra: object) -> Config:
    return apply_overrides(scenario_config("paper-exp1"), {"controller.discretisation": method, **extra})


def _inner_tf(c: InnerDiscrete, h: float) -> control.TransferFunction:
    z = control.tf([1.0, 0.0], [1.0], dt=h)
    return c.d + c.r1 * c.h / (z - 1.0) + c.r2 * c.bd / (z - c.ad)  # u = d e + r1 w1 + r2 w2 (gpi.InnerGPI)


def _outer_tf(c: OuterDiscrete, h: float) -> control.TransferFunction:
    z = control.tf([1.0, 0.0], [1.0], dt=h)
    return c.d + c.c * c.bd / (z - c.ad)  # y = d e + c x, x+ = ad x + bd e (gpi.OuterGPI)


def _motor_zoh(h: float, a: float = A, b: float = B) -> control.TransferFunction:
    num, den = signal.cont2discrete(([a], [1.0, b, 0.0]), h, method="zoh")[:2]
    return control.tf(np.ravel(num), den, dt=h)


def _link_zoh(omega0: float, h: float) -> control.TransferFunction:
    num, den = signal.cont2discrete(([omega0**2], [1.0, 0.0, omega0**2]), h, method="zoh")[:2]
    return control.tf(np.ravel(num), den, dt=h)


def _loop_poles(ctrl: control.TransferFunction, plant: control.TransferFunction) -> np.ndarray:
    """Roots of den_C den_G + num_C num_G: the unity-feedback loop, no cancellation attempted."""
    nc, dc = (np.ravel(x) for x in control.tfdata(ctrl))
    ng, dg = (np.ravel(x) for x in control.tfdata(plant))
    return np.roots(np.polyadd(np.polymul(dc, dg), np.polymul(nc, ng)))


def _assert_repeated(z: np.ndarray, at: float, multiplicity: int) -> None:
    assert z.size == multiplicity, z
    # A root of multiplicity m moves by about eps^(1/m) (relative) under rounding of the characteristic
    # polynomial's coefficients (6e-6 for m = 3, 1.2e-4 for m = 4); x50 for the conditioning of the
    # Diophantine solve and the pole-zero cancellations minreal removes. The O(1) error of the wrong
    # design (emulation moves z by ~0.1) is far outside.
    assert np.max(np.abs(z - at)) <= 50.0 * EPS ** (1.0 / multiplicity), (z, at)


@pytest.mark.parametrize("h", [5e-4, 2e-3, 1e-2])
@pytest.mark.parametrize("p", [40.0, 95.0, 95.0 * 0.9])
def test_pole_placement_inner_loop_at_exp_minus_p_ts(h: float, p: float) -> None:
    if p * h > 1.0:
        pytest.skip("refused by the feasibility check (p Ts > 1)")
    cfg = _config("pole-placement", **{"run.sample_time": h, "controller.inner_pole": p})
    inner = _controller(cfg, 15.2).design[1]
    _assert_repeated(_loop_poles(_inner_tf(inner, h), _motor_zoh(h)), np.exp(-p * h), 4)


@settings(max_examples=30, deadline=None)
@given(omega0=st.floats(3.0, 100.0), a=st.floats(1.0, 40.0))
def test_pole_placement_outer_loop_at_exp_minus_a_ts(omega0: float, a: float) -> None:
    cfg = _config("pole-placement", **{"controller.outer_pole": a})
    outer = _controller(cfg, omega0).design[0]
    _assert_repeated(_loop_poles(_outer_tf(outer, TS), _link_zoh(omega0, TS)), np.exp(-a * TS), 3)


def test_emulation_is_cont2discrete_of_the_continuous_controllers() -> None:
    """The old choice: the realisation equals scipy's ZOH of (35) and (28), and so do its (moved) poles."""
    c = _controller(_config("emulation"), 15.2)
    outer, inner = c.design
    ig, og = inner_gains(95.0, A, B), outer_gains(15.2, 10.0)
    for mine, (num, den) in ((_inner_tf(inner, TS), ([ig.a2, ig.a1, ig.a0], [1.0, ig.a3, 0.0])),
                             (_outer_tf(outer, TS), ([og.g1, og.g0], [1.0, og.g2]))):  # fmt: skip
        dnum, dden = signal.cont2discrete((num, den), TS, method="zoh")[:2]
        ref = control.tf(np.ravel(dnum), dden, dt=TS)
        w = np.exp(1j * np.linspace(0.01, 3.1, 50))
        # Same transfer function in two realisations: only rounding differs (gains up to 1.5e5 V/rad).
        np.testing.assert_allclose(mine(w), ref(w), rtol=1e-9)
    s = np.sort_complex(np.log(_loop_poles(_inner_tf(inner, TS), _motor_zoh(TS)).astype(complex)) / TS)
    # The figures: -28 +/- 28j and -120 +/- 185j (rounded to the rad/s).
    np.testing.assert_allclose(s, [-119.8 - 184.5j, -119.8 + 184.5j, -28.0 - 28.4j, -28.0 + 28.4j], atol=0.1)


def _full_loop_oracle(outer: OuterDiscrete, inner: InnerDiscrete, omega0: float, h: float) -> np.ndarray:
    """Both loops around the arm, interconnected by python-control; the arm by cont2discrete."""
    w2 = omega0**2
    arm_a = np.array([[0, 1, 0, 0], [-KC, -B, KC, 0], [0, 0, 0, 1], [w2, 0, -w2, 0]], dtype=float)
    arm_c = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [C / N, 0, -C / N, 0]])  # theta_m, theta_t, Gamma (3)
    d = signal.cont2discrete((arm_a, np.array([[0], [A], [0], [0]]), arm_c, np.zeros((3, 1))), h, method="zoh")
    arm = control.ss(d[0], d[1], d[2], d[3], dt=h, inputs="u", outputs=["thm", "tht", "gam"])
    co = control.tf2io(_outer_tf(outer, h), inputs="eo", outputs="yo")
    ci = control.tf2io(_inner_tf(inner, h), inputs="ei", outputs="uc")
    comp = control.tf2io(control.tf([1.0 / K_T], [1.0], dt=h), inputs="gam", outputs="uk")  # (18)
    blocks = [
        control.summing_junction(["r", "-tht"], "eo", dt=h),
        control.summing_junction(["yo", "-thm"], "ei", dt=h),
        control.summing_junction(["uc", "uk"], "u", dt=h),
    ]
    sys = control.interconnect([arm, co, ci, comp, *blocks], inputs=["r"], outputs=["tht"])
    return np.asarray(control.poles(sys))


@pytest.mark.parametrize("method", ["emulation", "pole-placement"])
@pytest.mark.parametrize(("omega0", "h"), [(9.0, 2e-3), (15.2, 2e-3), (30.0, 1e-3)])
def test_reported_poles_equal_an_independent_closed_loop(method: str, omega0: float, h: float) -> None:
    c = _controller(_config(method, **{"run.sample_time": h}), omega0)
    report = c.closed_loop_poles()
    assert report["discretisation"] == method and report["omega0"] == omega0
    assert report["designed"] == {"outer": -10.0, "inner": -95.0}
    outer, inner = c.design
    checks = (
        ("inner", _loop_poles(_inner_tf(inner, h), _motor_zoh(h))),
        ("outer", _loop_poles(_outer_tf(outer, h), _link_zoh(omega0, h))),
        ("full", _full_loop_oracle(outer, inner, omega0, h)),
    )
    for name, z in checks:
        want = np.sort_complex(np.log(z.astype(complex)) / h)
        got = np.sort_complex(np.array([complex(re, im) for re, im in report[name]]))
        # Repeated roots (pole placement: 4 at -95, 3 at -10) scatter by |s| eps^(1/4) / (|z| h)
        # ~ 1e-4 / 2e-3 ~ 0.05 rad/s in either computation; simple roots agree to ~1e-9 rad/s.
        assert got.size == want.size, name
        repeated = method == "pole-placement" and name != "full"
        np.testing.assert_allclose(got, want, atol=0.5 if repeated else 1e-6, err_msg=name)


def test_summary_reports_the_achieved_poles() -> None:
    s = simulate(_config("pole-placement", **{"run.duration": 0.6}), seed=0).summary
    poles = s["closed_loop_poles"]
    assert poles["discretisation"] == "pole-placement"
    assert poles["omega0"] == s["omega0_final"]
    inner = np.array(poles["inner"])
    # four at -95 rad/s: the repeated root's scatter (see above) is ~0.05 rad/s
    np.testing.assert_allclose(inner, [[-95.0, 0.0]] * 4, atol=0.5)
    np.testing.assert_allclose(np.array(poles["outer"]), [[-10.0, 0.0]] * 3, atol=0.05)


def test_pole_placement_inner_loop_is_faster_than_emulation() -> None:
    """The point of finding 8: the slowest inner pole ~-95 instead of ~-28 rad/s (real part)."""
    slowest = {
        m: max(re for re, _ in _controller(_config(m), 15.2).closed_loop_poles()["inner"])
        for m in ("emulation", "pole-placement")
    }
    assert slowest["emulation"] > -30.0 and slowest["pole-placement"] < -90.0

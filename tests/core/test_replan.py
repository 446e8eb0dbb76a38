"""Re-planning a move at an omega0 update (flexarm_core/control/replan.py): the join, its start, the cost."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from scipy.interpolate import BPoly

from flexarm_core import (
    COLUMNS,
    PARAM_SPECS,
    Config,
    RunSession,
    apply_overrides,
    omega0_from_tip_mass,
    scenario_config,
    simulate,
)
from flexarm_core import tip_mass_from_omega0 as tip_mass
from flexarm_core.batch import run_batch
from flexarm_core.config.params import EstimatorParams
from flexarm_core.control.replan import Join, provisional_ok
from flexarm_core.run.controller import Identification
from flexarm_core.run.from_request import abs_error_integral, requested_reference

IDENT_KEYS = tuple(Identification(0.0, "start").as_dict())

#: the move at once, guess 9 rad/s on a 22 rad/s arm: the guess's error builds until the update (re-plan and
#: provisional retunes off: the defaults' are ON)
BASE = {"controller.replan": False, "controller.provisional_start": 0.0, "plant.tip_mass": tip_mass(22.0),
        "run.known_shadow_max": 0.0}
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
    angle0, speed0, rms = rp.window.initial_state(k)
    assert rms < 1e-6  # noise-free: the line fits to the trapezoid's error
    tau = out.t - rp.window.t_start
    assert angle0 + speed0 * tau + k * rp.window.i2 == pytest.approx(x[2], abs=5e-7)
    assert speed0 + k * rp.window.i1 == pytest.approx(x[3], abs=1e-5)


def test_without_replan_the_tip_stays_off_its_reference_at_the_update() -> None:
    # the retune alone (bumpless reinit) keeps theta_m_ref continuous but leaves the tip's error to the outer loop
    quiet = {**BASE, "sensors.torque_noise_std": 0.0, "sensors.encoder_resolution": 0.0}
    s = RunSession(apply_overrides(Config(), quiet), seed=0)
    while not any(e.type == "omega0_update" for e in s.controller.events):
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


class _Window:
    """The estimator's face that :func:`provisional_ok` reads: estimate, params, fit sums and their spread."""

    def __init__(self, estimate: Any, sum_ap: Any, sum_pp: Any, variance: Any) -> None:
        self.estimate, self.params = estimate, EstimatorParams()
        self.fit = SimpleNamespace(projected=lambda: (sum_ap, sum_pp))
        self._fit_spread = lambda ap, pp: (variance, ap / pp)


def test_a_provisional_retune_needs_a_significant_step_towards_the_windows_fit() -> None:
    # the window's link fit w^2 = sum_ap / sum_pp = 400 (20 rad/s); var(w^2) from the relative sd of omega0:
    # sd(w^2) / w^2 = 2 sd(omega0) / omega0 (precision.relative_sd)
    band = (2.0, 100.0)

    def var(sd: float) -> float:
        return (2.0 * sd * 400.0) ** 2

    cases = [  # (estimate, in use, relative sd of the fit, allowed)
        (20.2, 9.0, 0.01, True),  # the guess 9 -> 20.2: 124 % against 2 sd = 2 %
        (20.1, 19.8, 0.01, False),  # 1.5 % < 2 sd: the noise could make that step (5x noise retuned 3-8 % off)
        (20.1, 19.8, 0.005, True),  # 1.5 % > 2 sd = 1 %
        (26.0, 21.0, 0.01, False),  # significant, but further from the window's fit than the omega0 in use
        (20.05, 20.0, 0.0001, False),  # within STEP (0.5 %)
        (150.0, 20.0, 0.01, False),  # outside the plausible band
        (math.nan, 20.0, 0.01, False),  # no estimate
    ]
    for w, in_use, sd, allowed in cases:
        assert bool(provisional_ok(_Window(w, 400.0, 1.0, var(sd)), in_use, band)) is allowed, (w, in_use, sd)
    # the batch's lanes take the same definition: each member's verdict is its single run's
    cols = [np.array(c, dtype=float) for c in zip(*[(w, u, var(sd)) for w, u, sd, _ in cases], strict=True)]
    many = provisional_ok(_Window(cols[0], np.full(len(cases), 400.0), np.ones(len(cases)), cols[2]), cols[1], band)
    assert many.tolist() == [c[3] for c in cases]


def _trust_cell_run(i: int, n: int, overrides: dict[str, object]) -> Config:
    """Run ``i`` of ``n`` of bench_trust's cell algebraic, 5x noise, payload change (bench/trust_runs.py)."""
    spec = PARAM_SPECS["plant.tip_mass"]
    assert spec.low is not None and spec.high is not None
    m = float(np.geomspace(spec.low, spec.high, n)[i])
    return apply_overrides(scenario_config("payload-change"), {
        "plant.tip_mass": m, "payload.new_tip_mass": 2.0 * m, "sensors.torque_noise_std": 5e-5, "run.duration": 10.0,
        "estimator.auto_reidentify": True, "run.known_shadow_max": 0.0, **overrides,
    })  # fmt: skip


def test_a_failed_identification_after_provisional_retunes_restarts_and_is_accepted() -> None:
    # 5x noise, 20 rad/s, the tip mass doubled at 3.7 s: the re-identification's first window (3.79 s, the end of
    # a move and the rest after it) does not settle. Before, its provisional retunes had left the controller on
    # its own running estimate, close enough that the residual monitor did not fire again: the run ended on a
    # failed identification and an omega0 nobody vetted (16 of 16 runs of the trust cell). Now it restarts: here
    # the next move restarts it first (reason move; the provisional restart itself: the batch test below).
    cfg = _trust_cell_run(6, 16, ON)
    r = simulate(cfg, seed=6)
    idents = r.summary["identifications"]
    truth = omega0_from_tip_mass(2.0 * cfg.plant.tip_mass, stiffness=cfg.plant.stiffness, length=cfg.plant.length)
    assert any(e["type"] == "omega0_provisional" and e["t"] > 3.7 for e in r.events)
    assert [d["reason"] for d in idents[-2:]] == ["residual", "move"]
    assert idents[-2]["failure"] is not None
    last = idents[-1]
    assert last["accepted"]
    assert abs(last["omega0_estimate"] / truth - 1.0) < 0.02  # the trust table's "more than 2 % off"


def test_a_batch_of_replanned_runs_is_its_single_runs() -> None:
    # re-plans, provisional retunes, a payload change and its re-identification, a failed identification restarted
    # after provisional retunes (5x noise, 30 rad/s), svf-ls, adaptation off: each member bit for bit its single run
    base = apply_overrides(Config(), {**BASE, **ON, "run.duration": 6.0, "payload.change_time": 3.7})
    members = [(22.0, 1.0, "algebraic", True, 0), (9.0, 2.0, "algebraic", True, 1), (30.0, 5.0, "algebraic", True, 2),
               (5.0, 1.0, "svf-ls", True, 4), (15.0, 1.0, "algebraic", False, 5)]  # fmt: skip
    cfgs = [apply_overrides(base, {"plant.tip_mass": tip_mass(w), "payload.new_tip_mass": 2.0 * tip_mass(w),
                                   "sensors.torque_noise_std": noise * 1e-5, "estimator.method": method,
                                   "controller.adapt": adapt}) for w, noise, method, adapt, _ in members]  # fmt: skip
    seeds = [m[-1] for m in members]
    batch = run_batch(cfgs, seeds, record=True)
    for i, (cfg, seed) in enumerate(zip(cfgs, seeds, strict=True)):
        single = simulate(cfg, seed=seed)
        for name in COLUMNS:  # the same float operations in the same order (tests/test_batch_parity.py)
            np.testing.assert_array_equal(batch.columns[name][i], single.columns[name], err_msg=f"{i}: {name}")
        assert batch.events[i] == single.events, i
        assert batch.identifications[i] == [{k: d[k] for k in IDENT_KEYS} for d in single.summary["identifications"]]
    kinds = [e["type"] for ev in batch.events for e in ev]
    assert kinds.count("omega0_provisional") >= 5
    assert any(d["reason"] == "provisional" for m in batch.identifications for d in m)  # the restart was exercised


def test_a_ramped_retune_replanned_in_a_batch_is_its_single_runs() -> None:
    # retune = ramp (a join applies the ramp's end at once): the other path of batch/replan.py
    base = apply_overrides(Config(), {**BASE, **ON, "run.duration": 3.5, "controller.retune": "ramp"})
    cfgs = [apply_overrides(base, {"plant.tip_mass": tip_mass(w)}) for w in (12.0, 25.0)]
    batch = run_batch(cfgs, [3, 4], record=True)
    for i, cfg in enumerate(cfgs):
        single = simulate(cfg, seed=3 + i)
        for name in COLUMNS:
            np.testing.assert_array_equal(batch.columns[name][i], single.columns[name], err_msg=f"{i}: {name}")
        assert batch.events[i] == single.events, i
    assert any(e["type"] == "omega0_provisional" for ev in batch.events for e in ev)

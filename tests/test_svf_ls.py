"""The SVF least-squares baseline: oracle recovery of omega0, and selection as estimator.method."""

from __future__ import annotations

import pytest

from flexarm_core import Config, ParamError, apply_overrides, scenario_config, simulate, tip_mass_from_omega0
from flexarm_core.config.params import TrajectoryParams
from flexarm_core.config.scenarios import PAPER_SCHEDULE
from flexarm_core.control.trajectory import RestToRest
from flexarm_core.identify.acceptance import omega0_band
from flexarm_core.identify.estimator import AlgebraicEstimator, EstimatorStatus, Omega0Estimator
from flexarm_core.identify.svf_ls import SVFLeastSquaresEstimator
from flexarm_core.run.controller import AdaptiveController

H = 2e-3  # s, the paper's sample time


def _open_loop(
    omega0: float, *, forgetting: float = 1.0, delta: float = 0.5, h: float = H
) -> SVFLeastSquaresEstimator:
    """Feed exact samples of the tip moving along the rest-to-rest reference (closed form), Gamma from eq (1).

    The motion starts at rest with its first four derivatives zero, as the arm does: SVF least squares,
    unlike the algebraic formula, does not cancel initial conditions (see svf_ls's docstring).
    """
    params = apply_overrides(Config(), {"estimator.forgetting": forgetting, "estimator.delta": delta}).estimator
    c, n = 1.6, 50.0
    ref = RestToRest(TrajectoryParams())
    band = omega0_band(stiffness=c, length=0.5)
    est = SVFLeastSquaresEstimator(params, stiffness=c, gear_ratio=n, sample_time=h, band=band)
    for k in range(round(delta / h) + 1):
        t = k * h
        xi, _, xi_dd, _, _ = ref.evaluate(t)
        gamma = (c / n) * xi_dd / omega0**2  # xi'' = omega0^2 (n/c) Gamma
        if est.update(t, xi + (n / c) * gamma, gamma):  # theta_m = xi + (n/c) Gamma (eq 4)
            break
    return est


@pytest.mark.parametrize("omega0", [8.0, 15.2, 30.0])
def test_noise_free_open_loop_recovers_omega0(omega0: float) -> None:
    est = _open_loop(omega0)
    assert est.status is EstimatorStatus.FROZEN
    # The only error is the sampled filter's (the held input of F s^2 xi), second order in Ts: measured
    # 2.2e-3 at Ts = 2 ms and Delta = 0.5 s for every omega0 (the test below shows the Ts^2 law). 3e-3 bounds it.
    assert est.frozen_value == pytest.approx(omega0, rel=3e-3)


def test_sampling_error_is_second_order() -> None:
    e2, e1 = (abs(_open_loop(15.2, h=h).frozen_value / 15.2 - 1.0) for h in (2e-3, 1e-3))
    # Halving Ts divides a second-order error by 4 (measured 0.250); [0.2, 0.3] excludes first order (0.5).
    assert 0.2 < e1 / e2 < 0.3


def test_forgetting_still_recovers_omega0() -> None:
    # Forgetting re-weights the same equation: the same second-order bound (measured 2.3e-3).
    assert _open_loop(15.2, forgetting=0.995).frozen_value == pytest.approx(15.2, rel=3e-3)


@pytest.mark.parametrize("omega0", [8.0, 30.0])
def test_noise_free_closed_loop_recovers_omega0(omega0: float) -> None:
    config = apply_overrides(scenario_config("paper-exp1"), {
        "estimator.method": "svf-ls", "sensors.torque_noise_std": 0.0, "sensors.encoder_resolution": 0.0,
        "plant.tip_mass": tip_mass_from_omega0(omega0),
    })  # fmt: skip
    s = simulate(config, seed=0).summary
    # Closed loop with Coulomb friction: the regression equation (1) does not involve the motor, so the
    # open-loop bound holds (measured 0.22% at 8 and 30 rad/s, Delta = 0.5 s).
    assert s["omega0_estimate"] == pytest.approx(omega0, rel=3e-3)


def test_method_selects_the_class_and_judging_is_shared() -> None:
    cfg = apply_overrides(Config(), {"estimator.method": "svf-ls"})
    assert isinstance(AdaptiveController(cfg).estimator, SVFLeastSquaresEstimator)
    assert isinstance(AdaptiveController(Config()).estimator, AlgebraicEstimator)
    for cls in (AlgebraicEstimator, SVFLeastSquaresEstimator):
        assert issubclass(cls, Omega0Estimator)
        assert not {"_judge", "_end", "close", "update"} & set(vars(cls)), "judging must stay in the base"
    with pytest.raises(ParamError, match=r"estimator\.method"):
        apply_overrides(Config(), {"estimator.method": "kalman"})
    with pytest.raises(ParamError, match=r"estimator\.forgetting"):
        apply_overrides(Config(), {"estimator.forgetting": 1.5})


def test_svf_ls_goes_through_the_same_acceptance() -> None:
    """svf-ls at the heavy end of the tip-mass range (true 2.53 rad/s): an older main accepted 3.10 at Delta
    and, with the relative rule "fits better than the omega0 in use (9)", 3.61 at the re-identification.
    At the paper's freeze (no settle extension) the first window (from rest) settles too slowly and is
    refused by the supervisor, with its reason. The re-identification's 3.61 came from the SVF filters
    restarted at rest mid-motion (their initial-state transient); the filters now run across restarts, so
    it is accepted, and within 2 %. With the default settle extension the first window is accepted once
    it settles, within 2 % too."""
    for extension in (0.0, Config().estimator.settle_extension):
        # on the paper's schedule (the move at t = 0, the freeze at Delta) and the nominal reference, the case this
        # was found in
        config = apply_overrides(Config(), {**PAPER_SCHEDULE, "controller.replan": False,
            "controller.provisional_start": 0.0,
            "plant.tip_mass": 1.0, "estimator.method": "svf-ls", "estimator.settle_extension": extension})  # fmt: skip
        s = simulate(config, seed=0).summary
        for ident in s["identifications"]:
            if ident["accepted"]:
                # 2 %: issue 9's bound on an accepted estimate
                assert abs(ident["omega0_estimate"] / ident["simulation_only"]["omega0_true"] - 1.0) <= 0.02, ident
        first, *later = s["identifications"]
        if extension == 0.0:
            assert first["verdict"] == "not_settled" and "did not settle" in first["failure"], first
            assert any(i["accepted"] and i["reason"] == "residual" for i in later), s["identifications"]
        else:
            assert first["accepted"] and first["t_update"] > config.estimator.delta, first


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_svf_ls_reidentifies_after_a_payload_change(seed: int) -> None:
    """bench_trust: with a payload change, 97 % of svf-ls runs ended on a failed identification: each
    re-identification restarted the SVF filters at rest mid-motion, and their transient biased the
    regression (refused as ill-conditioned, not settled, or off by 8 %). The filters now run across
    restarts: the re-identification after the change is accepted, within 2 % of the new truth."""
    config = apply_overrides(scenario_config("payload-change"), {
        "estimator.method": "svf-ls", "run.duration": 6.0, "run.known_shadow_max": 0.0})  # fmt: skip
    s = simulate(config, seed=seed).summary
    change = config.payload.change_time
    assert change is not None
    after = [i for i in s["identifications"] if i["t_start"] >= change and i["accepted"]]
    assert after, s["identifications"]
    truth = after[0]["simulation_only"]["omega0_true"]
    # 2 %: issue 9's bound on an accepted estimate
    assert abs(after[0]["omega0_estimate"] / truth - 1.0) <= 0.02, after[0]
    assert abs(s["omega0_final"] / truth - 1.0) <= 0.02

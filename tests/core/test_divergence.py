"""Loss of control (issue 9, finding 5): the detector on synthetic signals, in the closed loop, on hardware."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_core import Config, apply_overrides, simulate
from flexarm_core.arm.backend import SimulatedArm
from flexarm_core.config.params import DivergenceParams
from flexarm_core.run.session import RunSession
from flexarm_core.supervise.divergence import DivergenceDetector
from tests.mechanisms_on import with_mechanisms
from tests.unheld import payload_unheld

TS = 2e-3  # s, the default sample time
FINDING_5 = {"plant.tip_mass": 0.001}  # true omega0 80 rad/s, guess 9: unstable until the update at 0.5 s


def _detector(**kw: object) -> DivergenceDetector:
    return DivergenceDetector(DivergenceParams(**kw), sample_time=TS)  # type: ignore[arg-type]


# ---- the block alone, against closed forms ----
def test_window_figures_equal_numpy_over_the_last_window() -> None:
    """Running sums (with their periodic resync) against numpy on the last n samples of a random signal."""
    det = _detector(window=0.05)  # 25 samples
    rng = np.random.default_rng(3)
    e = rng.normal(0.0, 0.05, 1000)
    sat = rng.random(1000) < 0.3
    for k in range(1000):
        det.update(float(e[k]), saturated=bool(sat[k]))
        if k >= det.n - 1:
            last = slice(k + 1 - det.n, k + 1)
            # rounding of running sums over 25 terms: ~25 eps relative; 1e-12 leaves margin
            assert det.rms == pytest.approx(math.sqrt(np.mean(e[last] ** 2)), rel=1e-12)
            assert det.saturated_fraction == np.mean(sat[last])  # integer counts: exact


def test_constant_error_above_the_bound_is_lost_when_the_window_fills() -> None:
    det = _detector(window=0.2, max_tip_error=0.75)
    verdicts = [det.update(0.8, saturated=False) for _ in range(det.n + 50)]
    fired = [k for k, v in enumerate(verdicts) if v is not None]
    assert fired == [det.n - 1]  # first full window, and once per episode (hysteresis)
    v = verdicts[det.n - 1]
    assert v is not None and v.trigger == "tracking" and v.tip_error_rms == pytest.approx(0.8, rel=1e-12)
    assert "0.75 rad" in v.reason(det.params)


def test_saturation_needs_a_growing_error() -> None:
    n = _detector().n
    # at rest the inner loop may chatter at the limit with a mrad tip error: not a divergence
    det = _detector()
    assert all(det.update(1e-3, saturated=True) is None for _ in range(3 * n))
    # saturated and shrinking from 0.5 rad: a big move being worked off, not a divergence
    det = _detector()
    assert all(det.update(0.5 * (1.0 - k / (3 * n)), saturated=True) is None for k in range(3 * n))
    # saturated and growing past the floor (0.075 rad): lost, by the saturation trigger
    det = _detector()
    out = [det.update(0.1 + 0.4 * k / n, saturated=True) for k in range(n)]
    assert out[-1] is not None and out[-1].trigger == "saturation" and det.lost


def test_recovery_needs_a_window_below_half_the_bound() -> None:
    det = _detector(max_tip_error=0.75)
    for _ in range(det.n):
        det.update(1.0, saturated=False)
    assert det.lost
    for _ in range(2 * det.n):
        det.update(0.5, saturated=False)  # below the bound, above half of it: still lost
    assert det.lost
    for _ in range(det.n):
        det.update(0.3, saturated=False)
    assert not det.lost and det.episodes == 1


# ---- in the closed loop ----
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_finding_5_is_reported_and_contained(seed: int) -> None:
    cfg = apply_overrides(with_mechanisms("paper-exp1"), FINDING_5)
    r = simulate(cfg, seed=seed)
    loss = r.summary["loss_of_control"]
    assert loss is not None, r.summary["events"]
    # the divergence grows from ~0.1 s; the update at 0.5 s would end it: it must be caught before
    assert 0.1 < loss["t"] < 0.5
    assert loss["response"].startswith("last_good")  # simulation default (auto)
    assert "conservative" in loss["response"]  # guess 9 is the only omega0 so far
    events = [e for e in r.events if e["type"] == "loss_of_control"]
    assert len(events) == 1 and events[0]["t"] == loss["t"]
    # without the detector the tip error reaches 1.7-2.2 rad (issue 9); with the conservative response
    # the peak is 0.43-0.62 of that (measured, seeds 0-2): demand 0.7
    free = simulate(apply_overrides(cfg, {"divergence.enabled": False}), seed=seed)
    e_free = np.abs(free.columns["theta_t_true"] - free.columns["theta_t_ref"]).max()
    e_held = np.abs(r.columns["theta_t_true"] - r.columns["theta_t_ref"]).max()
    assert e_free > 1.5 and e_held < 0.7 * e_free, (e_free, e_held)
    assert free.summary["loss_of_control"] is None


@pytest.mark.parametrize("name", ["paper-exp1", "paper-exp2", "payload-change", "fixed-omega0"])
def test_nominal_runs_never_lose_control(name: str) -> None:
    # 5 seeds (was 20): the bounds sit 7.5x above these scenarios' peak tip error, measured over 20
    # seeds each (DivergenceParams), so a false trigger here is a defect of the detector or the loop,
    # which shows on any seed, not a tail of the sensor noise that more seeds would reach
    for seed in range(5):
        r = simulate(with_mechanisms(name), seed=seed)  # the detector on (the paper presets turn it off)
        assert r.summary["loss_of_control"] is None, (name, seed, r.summary["loss_of_control"])
        assert not any(e["type"] == "loss_of_control" for e in r.events)


def test_a_wrong_retune_falls_back_to_the_last_good_omega0() -> None:
    """omega0 80 (right) for 1.5 s, then a forced retune to 9: the loop diverges; last_good restores 80."""
    cfg = apply_overrides(
        with_mechanisms("paper-exp1"),
        {**FINDING_5, "controller.omega0_initial": 80.0, "trajectory.moves": 3, "run.duration": 4.0,
         "estimator.auto_reidentify": False},
    )  # fmt: skip
    s = RunSession(cfg, seed=0)
    while not s.done:
        if abs(s.t - 2.0) < 1e-9:
            s.controller.set_omega0(9.0, t=s.t, reason="test")
        s.step()
    r = s.result()
    loss = r.summary["loss_of_control"]
    assert loss is not None and 2.0 < loss["t"] < 2.5, r.summary["events"]
    # the omega0 that held control: the first identification's if it was accepted (the supervisor may
    # refuse it at 80 rad/s with this excitation), else the right initial value
    start = [e for e in r.events if e["type"] == "omega0_update" and e["reason"] == "start"]
    good = start[0]["omega0"] if start else cfg.controller.omega0_initial
    back = [e for e in r.events if e["type"] == "omega0_update" and e["reason"] == "loss_of_control"]
    assert len(back) == 1 and back[0]["omega0"] == good and back[0]["t"] == loss["t"]
    assert loss["recovered_t"] is not None and not loss["lost_at_end"]


class _Rig(SimulatedArm):
    """A simulated arm that looks like hardware: no truth, and payload changes raise as on the UDP bridge."""

    name = "udp-bridge"

    def truth(self) -> None:  # type: ignore[override]
        return None

    def set_tip_mass(self, tip_mass: float) -> None:
        raise NotImplementedError("the bridge cannot change a real payload")


def _run(s: RunSession) -> None:
    while not s.done:
        s.step()


def test_hardware_default_stops_at_zero_volts() -> None:
    cfg = apply_overrides(with_mechanisms("paper-exp1"), FINDING_5)
    s = RunSession(cfg, backend=_Rig(cfg, np.random.default_rng(0)))
    _run(s)
    r = s.result()
    loss = r.summary["loss_of_control"]
    assert loss is not None and loss["response"].startswith("stop")
    t, u = r.columns["t"], r.columns["u"]
    assert np.all(u[t >= loss["t"]] == 0.0) and np.any(u[t < loss["t"]] != 0.0)
    assert not r.summary["emergency_stopped"]  # a loss of control, not an operator's e-stop


@pytest.mark.parametrize("response", ["stop", "conservative", "last_good"])
def test_the_response_is_configurable(response: str) -> None:
    cfg = apply_overrides(with_mechanisms("paper-exp1"), {**FINDING_5, "divergence.response": response})
    loss = simulate(cfg, seed=0).summary["loss_of_control"]
    assert loss is not None and loss["response"].startswith(response)


def test_the_detector_never_reads_the_truth() -> None:
    """Same sensors, a lying truth: the same verdict at the same sample."""

    class Liar(SimulatedArm):
        def truth(self) -> tuple[float, float]:
            return 100.0, 1.0

    cfg = apply_overrides(with_mechanisms("paper-exp1"), FINDING_5)
    honest = simulate(cfg, seed=0).summary["loss_of_control"]
    s = RunSession(cfg, backend=Liar(cfg, np.random.default_rng(0)))
    _run(s)
    assert s.result().summary["loss_of_control"] == honest


def test_the_detector_bounds_are_parameters_with_units() -> None:
    from flexarm_core import PARAM_SPECS

    for key, unit in [("divergence.window", "s"), ("divergence.max_tip_error", "rad")]:
        spec = PARAM_SPECS[key]
        assert spec.unit == unit and spec.low is not None and spec.high is not None and spec.doc
    with pytest.raises(ValueError, match=r"divergence\.response"):
        apply_overrides(Config(), {"divergence.response": "pray"})


# true omega0 2.83 rad/s, guess 9; with the outer pole the set 10 rad/s whatever the noise voltage: the
# default limit (controller.max_noise_voltage, tuning.py) lowers it to 4.9 rad/s here, and the amplifier
# then clips in 0.7 % of the samples instead of 40 %, with no loss of control to fall back from
HEAVY = {"plant.tip_mass": 0.8, "payload.change_time": None, "controller.max_noise_voltage": 0.0}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_an_identified_omega0_is_kept_when_a_heavy_payload_saturates(seed: int) -> None:
    """A 0.8 kg tip saturates the amplifier in every move even under the true omega0 (40 % of samples;
    the loop that knows omega0 tracks through it). Falling back from the identified 2.83 rad/s to the
    guess 9 made such runs lose control five times over (bench_trust's low end): the fallback must
    not throw away an omega0 identified from the run's own data."""
    r = simulate(payload_unheld(HEAVY), seed=seed)
    s = r.summary
    assert not any(e["type"] == "omega0_update" and e["reason"] == "loss_of_control" for e in r.events)
    assert len(s["identifications"]) == 1 and s["identifications"][0]["accepted"]
    loss = s["loss_of_control"]
    assert loss is None or "kept" in loss["response"], loss
    # moves 2-4 run under the identified omega0: the known-omega0 loop tracks them at 0.4-0.6 mrad RMS
    # (these seeds); 5 mrad is 10x that, far below the 0.26-4.3 rad of the fallback's runs
    assert all(m["rms_tip_error"] < 5e-3 for m in s["moves"][1:]), s["moves"]

"""The residual monitor (issue 9, finding 2): fires on a real payload change, not on noise.

Unit tests feed :class:`ResidualMonitor` the link equation's two sides in closed
form; the scenario tests run the loop at 5x the default strain-gauge noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_core import Config, apply_overrides, scenario_config, simulate, tip_mass_from_omega0
from flexarm_core.identify.monitor import RELEASE, ResidualMonitor
from flexarm_core.identify.running_fit import RunningFit

NOISE_5X = 5e-5  # N m: 5x sensors.torque_noise_std, the level of finding 2
OFF = 0.02  # "more than 2 % off the truth" (issue 9)


class _Fed:
    """A residual monitor and the running fit it judges, fed the link equation's two sides directly."""

    def __init__(self, sample_time: float, overrides: dict[str, object]) -> None:
        cfg = apply_overrides(Config(), overrides)
        est = cfg.estimator
        n_over_c = cfg.plant.gear_ratio / cfg.plant.stiffness
        self.fit = RunningFit(window=est.residual_window, sample_time=sample_time, n_over_c=n_over_c)
        self.monitor = ResidualMonitor(est, sample_time=sample_time, fit=self.fit)

    def update(self, accel: float, phi: float, omega0: float, *, judge: bool) -> bool:
        # No measured torque (gamma = 0): the gauge noise model's variance is then 0, and the standard error
        # is the unexplained residual's alone (running_fit.py's docstring).
        self.fit.accumulate(accel, phi, 0.0)
        return self.monitor.update(omega0, judge=judge)

    @property
    def mismatch(self) -> float:
        return float(self.monitor.mismatch)

    @property
    def significance(self) -> float:
        return float(self.monitor.significance)


def _monitor(sample_time: float = 2e-3, **overrides: object) -> _Fed:
    return _Fed(sample_time, dict(overrides))


def test_exact_mismatch_fires_after_the_dwell() -> None:
    """a = 0.5 w^2 phi: the running fit is exactly half of w^2 whatever the window, so the mismatch is -0.5
    from the first judged sample, the unexplained part is zero (significance infinite) and the monitor
    fires on the dwell-th judged sample (residual_time = 0.04 s at 2 ms: 20), not before. The sums run
    unjudged first (as between a freeze and the next judgement) so the window holds energy."""
    m = _monitor()
    w = 15.2
    fired = []
    for k in range(160):
        phi = 0.04 * math.sin(15.0 * k * 2e-3) + 0.02  # rad; 0.5 w^2 RMS(phi) = 4 rad/s^2 > residual_min_accel
        fired.append(m.update(0.5 * w * w * phi, phi, w, judge=k >= 100))
    assert m.mismatch == pytest.approx(-0.5, abs=1e-12)  # rounding only
    assert fired.index(True) == 100 + 19


def test_hysteresis_holds_between_the_thresholds_and_restarts_below() -> None:
    """With Ts = 0.5 s the running sums' weight is 1 - exp(-0.5/0.005) = 1.0: each sample is judged alone,
    so the mismatch is exactly the one fed. Dwell: residual_time 2 s / 0.5 s = 4 samples."""
    threshold = 0.2
    between = 0.5 * (1.0 + RELEASE) * threshold  # above RELEASE * threshold, below threshold
    cases = [
        ([0.3, 0.3, between, 0.3, 0.3], 4),  # the count holds over the sample in between: fires on the 5th
        ([0.3, 0.3, 0.3, 0.5 * RELEASE * threshold, 0.3, 0.3, 0.3], None),  # below the release: starts again
    ]
    for mismatches, fires_at in cases:
        m = _monitor(0.5, **{"estimator.residual_window": 0.005, "estimator.residual_time": 2.0,
                             "estimator.residual_threshold": threshold})
        w, phi = 10.0, 0.1
        fired = [m.update((1.0 + x) * w * w * phi, phi, w, judge=True) for x in mismatches]
        assert (fired.index(True) if True in fired else None) == fires_at, fired


def test_noise_floor_is_measured_from_the_data() -> None:
    """A 30 % mismatch (above the 0.2 threshold) with white noise on a: the standard error of the running
    fit is sigma / sqrt(n_eff S_pp), n_eff = (2 - alpha)/alpha = 49 samples for a 0.05 s window at 2 ms
    and S_pp = A^2/2 for phi = A sin. So the significance is 0.3 w^2 A sqrt(n_eff / 2) / sigma; sigma
    sets it to 40 (fires) or to 1 (must not fire, however long)."""
    w, amplitude, h = 15.2, 0.02, 2e-3
    n_eff = 49.0
    rng = np.random.default_rng(7)
    for z_expected, should_fire in ((40.0, True), (1.0, False)):
        sigma = 0.3 * w * w * amplitude * math.sqrt(n_eff / 2.0) / z_expected
        m = _monitor()
        fired, z = False, []
        for k in range(3000):
            phi = amplitude * math.sin(15.0 * k * h)
            accel = 1.3 * w * w * phi + sigma * rng.standard_normal()
            fired |= m.update(accel, phi, w, judge=True)
            if k > 100:
                z.append(m.significance)
        assert fired is should_fire
        # The measured significance follows the closed form: the variance estimate of 49 samples scatters
        # by sqrt(2/49) = 20 %, the mismatch estimate by 1/z; a factor 1.5 either way holds both.
        assert z_expected / 1.5 < float(np.median(z)) < 1.5 * z_expected


def test_no_judgement_without_energy_in_the_window() -> None:
    """A 50 % mismatch on a motion whose tip acceleration (1.5 w^2 |phi| = 0.35 rad/s^2) is under
    residual_min_accel (2 rad/s^2): not judged, never fires."""
    m = _monitor()
    w = 15.2
    phi = 1e-3
    assert not any(m.update(1.5 * w * w * phi, phi, w, judge=True) for _ in range(200))
    assert m.mismatch == 0.0


def test_paper_exp1_at_5x_noise_does_not_reidentify() -> None:
    """Today's main re-identified spuriously in 10 of 10 seeds (mismatch ratio against a fixed 0.2)."""
    config = apply_overrides(scenario_config("paper-exp1"), {"sensors.torque_noise_std": NOISE_5X})
    for seed in range(5):
        idents = simulate(config, seed=seed).summary["identifications"]
        assert [i["reason"] for i in idents] == ["start"], (seed, idents)


def test_payload_change_at_5x_noise_ends_on_the_right_omega0() -> None:
    """Today's main ended seed 1 on 39.28 rad/s for a true 10.79, and 4 of 10 seeds more than 2 % off."""
    config = apply_overrides(scenario_config("payload-change"), {"sensors.torque_noise_std": NOISE_5X})
    truth_after = Config().plant.omega0 * math.sqrt(Config().plant.tip_mass / config.payload.new_tip_mass)
    assert truth_after == pytest.approx(10.787, rel=1e-4)  # sqrt(1.6 / (0.055 * 0.25))
    for seed in range(5):
        s = simulate(config, seed=seed).summary
        assert abs(s["omega0_final"] / truth_after - 1.0) <= OFF, (seed, s["identifications"])
        for ident in s["identifications"]:
            if ident["accepted"]:
                truth = ident["simulation_only"]["omega0_true"]
                assert abs(ident["omega0_estimate"] / truth - 1.0) <= OFF, (seed, ident)


def test_changed_payload_is_detected_at_the_range_ends() -> None:
    """The monitor's normalisation does not depend on omega0: a change from 0.9 to 0.1 of the tip-mass
    range's omega0 (both directions) is detected and re-identified right, or failed openly."""
    for start, end in ((12.0, 40.0), (40.0, 12.0)):
        config = apply_overrides(
            scenario_config("payload-change"),
            {
                "plant.tip_mass": tip_mass_from_omega0(start),
                "payload.new_tip_mass": tip_mass_from_omega0(end),
                "controller.omega0_initial": start,
            },
        )
        s = simulate(config, seed=2).summary
        after = [i for i in s["identifications"] if i["t_start"] >= 2.2]
        assert after and after[0]["reason"] == "residual", s["identifications"]
        for ident in after:
            assert (ident["accepted"] and abs(ident["omega0_estimate"] / end - 1.0) <= OFF) or ident["failure"]
        assert abs(s["omega0_final"] / end - 1.0) <= OFF

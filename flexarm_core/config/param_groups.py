"""The parameter groups of a run (plant, sensors, estimator, controller, trajectory, run,
payload, divergence): frozen dataclasses whose fields carry unit, range and text (:func:`param`).
Defaults are the paper's Table I and Sec. IV values where the paper gives one; the others are
documented at the field. :class:`flexarm_core.config.params.Config` holds one of each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexarm_core.config.estimator_params import EstimatorParams
from flexarm_core.config.param_spec import param as _p

__all__ = [
    "ControllerParams", "DivergenceParams", "EstimatorParams", "PayloadParams", "PlantParams", "RunParams",
    "SensorParams", "TrajectoryParams", "omega0_from_tip_mass", "tip_mass_from_omega0",
]


@dataclass(frozen=True)
class PlantParams:
    """DC motor + gear + flexible link with tip mass (eqs 1-3, 19-21; Table I)."""

    motor_inertia: float = _p(6.87e-5, "kg m^2", 1e-7, 1e-1, "motor rotor inertia J (Table I)")
    viscous_friction: float = _p(1.041e-3, "N m s", 0.0, 1.0, "motor viscous friction v (Table I)")
    torque_constant: float = _p(0.21, "N m/V", 1e-3, 10.0, "electromechanical constant k (Table I)")
    gear_ratio: float = _p(50.0, "", 1.0, 1000.0, "reduction ratio n (Table I)")
    coulomb_torque: float = _p(
        5e-3,
        "N m",
        0.0,
        1.0,
        "Coulomb friction on the motor side (assumed: the paper gives none)",
        detail=(
            "Coulomb friction magnitude on the motor side; the paper calls it unknown, 5e-3 N m is our "
            "assumption"
        ),
    )
    stiffness: float = _p(1.6, "N m", 1e-2, 100.0, "link stiffness c (Sec. IV)")
    length: float = _p(0.5, "m", 0.05, 5.0, "link length L (Sec. IV)")
    tip_mass: float = _p(0.0277, "kg", 1e-3, 1.0, "tip mass m; 27.7 g gives omega0 = 15.2 rad/s")
    voltage_limit: float = _p(10.0, "V", 0.1, 100.0, "amplifier saturation (Sec. IV: +-10 V)")

    @property
    def A(self) -> float:
        """k/(n J) in rad/(V s^2), link side (eq 21)."""
        return self.torque_constant / (self.gear_ratio * self.motor_inertia)

    @property
    def B(self) -> float:
        """v/J in 1/s (eq 21)."""
        return self.viscous_friction / self.motor_inertia

    @property
    def omega0(self) -> float:
        """True natural frequency sqrt(c/(m L^2)) in rad/s (eq 5)."""
        return omega0_from_tip_mass(self.tip_mass, stiffness=self.stiffness, length=self.length)


def omega0_from_tip_mass(tip_mass: float, *, stiffness: float = 1.6, length: float = 0.5) -> float:
    """omega0 = sqrt(c / (m L^2)) in rad/s for a tip mass in kg."""
    return math.sqrt(stiffness / (tip_mass * length**2))


def tip_mass_from_omega0(omega0: float, *, stiffness: float = 1.6, length: float = 0.5) -> float:
    """Inverse of :func:`omega0_from_tip_mass`: m = c / (L^2 omega0^2) in kg."""
    return stiffness / (length**2 * omega0**2)


@dataclass(frozen=True)
class SensorParams:
    """Motor encoder and strain gauge (Sec. IV-A)."""

    encoder_resolution: float = _p(7e-5, "rad", 0.0, 1e-2, "encoder step, link side; 0 = exact")
    torque_noise_std: float = _p(
        1e-5,
        "N m",
        0.0,
        1e-2,
        "std of the Gaussian noise on the measured coupling torque",
        detail=(
            "std of additive Gaussian noise on the coupling torque; 1e-5 N m is about 1% of the peak coupling "
            "torque of the default 1 rad move (about 1.2e-3 N m)"
        ),
    )


@dataclass(frozen=True)
class ControllerParams:
    """Two-stage GPI (eqs 28, 31-32, 35, 37-38) and its adaptation."""

    omega0_initial: float = _p(9.0, "rad/s", 0.5, 200.0, "initial guess of omega0 (paper: 9 or 20 rad/s)")
    adapt: bool = _p(True, "", None, None, "update the controller with the identified omega0")
    outer_pole: float = _p(10.0, "rad/s", 0.1, 200.0, "outer-loop closed-loop poles at -a (Sec. IV: 10)")
    inner_pole: float = _p(95.0, "rad/s", 1.0, 2000.0, "inner-loop closed-loop poles at -p (Sec. IV: 95)")
    max_noise_voltage: float = _p(
        2.5, "V", 0.0, 100.0,
        "largest RMS noise voltage; the outer pole is lowered to meet it; 0 = no limit",
        detail=(
            "largest RMS voltage the sensors' noise (sensors.torque_noise_std, the encoder's step) may drive "
            "through the loop: where the loop tuned at an omega0 would exceed it, its outer pole is lowered "
            "below outer_pole until it does not (flexarm_core/control/tuning.py). The tip is computed from the strain "
            "gauge, whose noise the outer gain g1 = 3 a^2/omega0^2 - 1 amplifies: with a = 10 rad/s at the "
            "default noise the amplifier chattered at +-10 V in half the samples on the softest arm (2.53 "
            "rad/s, 14 V RMS predicted). 2.5 V: a quarter of the +-10 V limit, so noise alone reaches it less "
            "than once in 10^4 samples; the amplifier clipped in 0-1 % of the samples at 2.5-3.8 rad/s instead "
            "of 11-47 %, but the slower loop recovers more slowly from the guess's error (second move at 2.53 "
            "rad/s: 6.2 mrad RMS against 0.3; 4 V: 2 % and 1.6 mrad; bench/bench_noise_voltage.py); 0 = no "
            "limit (the paper's presets)"
        ),
    )  # fmt: skip
    anti_windup: bool = _p(True, "", None, None, "hold the inner integrator while the amplifier saturates")
    discretisation: str = _p(
        "emulation", "", None, None,
        "continuous design to discrete: ZOH emulation (the paper's) or pole placement",
        detail=(
            "how the continuous design becomes the discrete controller: ZOH emulation of (28), (35) (the "
            "paper's; at p Ts = 0.19 it moves the inner poles from -95 to -28+-28j, -120+-185j) or direct "
            "discrete pole placement of the same structure (poles at exp(-p Ts), exp(-a Ts) for the ZOH motor "
            "and link models). Emulation is the default: before the first identification the guess is wrong, "
            "and emulation stays stable with guess 9 up to a true omega0 of 37.5 rad/s against 32.9 for pole "
            "placement, and runs configurations (c = 8 N m, guess 150 rad/s) whose pole-placement design is "
            "unstable; pole placement tracks 3x better after the update (bench/bench_retune.py, "
            "docs/ARCHITECTURE.md)"
        ),
        choices=("emulation", "pole-placement"),
    )  # fmt: skip
    retune: str = _p(
        "reinit", "", None, None,
        "at a retune: reinit the states (bumpless), ramp the gains, or none (the paper's)",
        detail=(
            "bumpless transfer at an omega0 update or pole change: re-initialise the controller states so "
            "theta_m_ref and the inner output stay continuous; ramp the coefficients over ramp_periods; or "
            "none (the paper's raw swap, which steps theta_m_ref by ~0.014 rad in paper-exp1)"
        ),
        choices=("reinit", "ramp", "none"),
    )  # fmt: skip
    ramp_periods: int = _p(25, "periods", 1, 1000, "length of the coefficient ramp when retune = ramp")
    replan: bool = _p(
        True, "", None, None,
        "at an omega0 update, re-plan the reference from the arm's state back to nominal",
        detail=(
            "at an omega0 update (or provisional retune) of an adapting loop, the reference is re-planned from "
            "the arm's state with the new omega0 (flexarm_core/control/replan.py): the tip rejoins the nominal "
            "reference within the shortest join whose feedforward stays within replan_voltage, instead of the "
            "outer loop recovering the error built under the old omega0 at its poles"
        ),
    )  # fmt: skip
    replan_voltage: float = _p(3.0, "V", 0.5, 10.0, "largest feedforward voltage of a re-planned join (replan)")
    provisional_start: float = _p(
        0.12, "s", 0.0, 10.0,
        "retune to the running estimate from this long into a motion; 0 = off",
        detail=(
            "from this long after a motion began, for an identification open since then, every "
            "provisional_period until it ends, the running estimate (where it lies in the plausible band, "
            "moves omega0 by more than 0.5 % and by more than 2 standard deviations of the window's fit, "
            "towards that fit) retunes the controller provisionally (event omega0_provisional, not an "
            "accepted identification; with replan, the reference is re-planned each time). An identification "
            "that ends failed after such retunes restarts at once (reason provisional); 0 = off"
        ),
    )  # fmt: skip
    provisional_period: float = _p(0.02, "s", 0.002, 1.0, "time between provisional retunes (provisional_start)")


@dataclass(frozen=True)
class TrajectoryParams:
    """Rest-to-rest tip reference (degree-9 polynomial, 4 continuous derivatives)."""

    amplitude: float = _p(1.0, "rad", -3.2, 3.2, "tip travel of one move")
    move_time: float = _p(1.0, "s", 0.05, 60.0, "duration of one move")
    start_time: float = _p(0.0, "s", 0.0, 60.0, "time the first move starts")
    moves: int = _p(1, "", 1, 1000, "number of moves; even moves go back to the start")
    dwell_time: float = _p(0.5, "s", 0.0, 60.0, "rest between moves")


@dataclass(frozen=True)
class RunParams:
    """Length and sampling of a run."""

    duration: float = _p(
        2.0, "s", 0.01, 3600.0,
        "run length",
        detail=(
            "run length; 2 s (the paper's): the default move starts at once and is judged over the 1.5 s from "
            "its start"
        ),
    )
    sample_time: float = _p(2e-3, "s", 5e-4, 1e-2, "control period Ts (Sec. IV: 2 ms)")
    known_shadow_max: float = _p(
        30.0, "s", 0.0, 3600.0,
        "simulation only: replay the run with omega0 known up to this time; 0 = off",
        detail=(
            "simulation only: after the run, replay it with the true omega0 known (controller.adapt=false, "
            "same seed, retuned to the truth at a payload change) up to the last move whose window ends by "
            "this time, and report each move's tip error ratio to that loop (flexarm_core/run/known_shadow.py); "
            "costs one more simulation of that span (measured ~0.1 s CPU per 2 s of run at 2 ms: simulate() "
            "about doubles); 0 = off"
        ),
    )


@dataclass(frozen=True)
class PayloadParams:
    """A tip-mass change during the run (payload-change scenario)."""

    change_time: float | None = _p(None, "s", 0.0, 3600.0, "time of the tip-mass change", optional=True)
    new_tip_mass: float = _p(0.055, "kg", 1e-3, 1.0, "tip mass after the change")


@dataclass(frozen=True)
class DivergenceParams:
    """Loss-of-control detector (:mod:`flexarm_core.supervise.divergence`) and what the loop does then.

    Default bounds from measured runs (``bench``-style, 20 seeds each, measured tip error by eq 30,
    0.2 s windows): the nominal scenarios (paper-exp1/2, fixed-omega0, payload-change) peak at
    0.10 rad RMS and 2 % saturated samples; the heaviest allowed payload (1 kg, guess 9 rad/s) lags
    up to 0.64 rad RMS and recovers by itself; the unstable loop of the lightest tip (1 g,
    guess 9) reaches 1.5-1.9 rad RMS with 98-100 % saturated samples.
    """

    enabled: bool = _p(True, "", None, None, "watch for loss of control (divergence) during a run")
    window: float = _p(
        0.2, "s", 0.01, 5.0,
        "sliding window of the loss-of-control detector",
        detail=(
            "sliding window of the detector: two outer-loop time constants (1/a = 0.1 s at a = 10 rad/s), so "
            "a retune spike or a payload step does not count but a divergence is caught within ~0.3 s"
        ),
    )
    max_tip_error: float = _p(
        0.75, "rad", 0.01, 10.0,
        "loss of control when the window's RMS tip error exceeds this",
        detail=(
            "loss of control when the RMS tip error (from the sensors, eq 30) over the window exceeds this: "
            "7.5x the nominal peak (0.10 rad), above the 1 kg payload's self-recovering lag (0.64 rad), half "
            "of what a diverging loop reaches (1.5 rad)"
        ),
    )
    max_saturated_fraction: float = _p(
        0.9, "", 0.05, 1.0,
        "loss of control also when this share of the window saturated",
        detail=(
            "loss of control also when at least this share of the window's samples saturated while the tip "
            "error grew (nominal: at most 0.02; diverging: 0.98-1)"
        ),
    )
    response: str = _p(
        "auto", "", None, None,
        "on loss of control: auto, last_good, conservative (motor angle only) or stop",
        detail=(
            "what the loop does on loss of control: last_good = retune to the omega0 in use the last time "
            "control held (conservative gains if that is the omega0 in use now; nothing if the omega0 in use "
            "is the estimate of the last accepted identification, since it fits the run's data); conservative "
            "= outer tip feedback off (motor-angle control only, stable for any omega0) until the next "
            "accepted identification; stop = 0 V for the rest of the run; auto = stop on hardware, last_good "
            "in simulation"
        ),
        choices=("auto", "last_good", "conservative", "stop"),
    )

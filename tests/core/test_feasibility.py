"""One validation of a whole configuration (issue 9, finding 4): in-range combinations run or are refused up front.

Every path that builds a config goes through ``configure.apply_overrides``
(``config_from_nested`` too: CLI, REST, dashboard, experiments, sweeps,
mid-run changes), which calls :func:`flexarm_core.run.feasibility.check_feasible`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from flexarm_core import Config, RunSession, apply_overrides, config_from_nested, simulate
from flexarm_core.config.params import PARAM_SPECS, ParamError, ParamSpec
from flexarm_core.control.plan import PlanCache
from flexarm_core.identify.acceptance import omega0_band
from flexarm_core.run.known_shadow import result_with_shadow
from flexarm_core.run.session import RunResult


def test_the_issues_configuration_is_refused_naming_a3_and_the_motor() -> None:
    """``--set plant.motor_inertia=1e-7 --set plant.viscous_friction=0.1``: OverflowError in the GPI on main."""
    overrides = {"plant.motor_inertia": 1e-7, "plant.viscous_friction": 0.1}
    with pytest.raises(ParamError) as err:
        apply_overrides(Config(), overrides)
    assert err.value.key == "controller.inner_pole"
    for word in ("a3 = 4p - B", "plant.motor_inertia", "plant.viscous_friction", "B = v/J = 1e+06"):
        assert word in str(err.value)
    with pytest.raises(ParamError):  # the REST API's nested form, same check
        config_from_nested({"plant": {"motor_inertia": 1e-7, "viscous_friction": 0.1}})


def test_a3_names_the_smallest_inner_pole_that_works() -> None:
    # B = 1e-3/1e-5 = 100 1/s: a3 = 4p - B > 0 needs p > 25 rad/s.
    base = apply_overrides(Config(), {"plant.motor_inertia": 1e-5, "plant.viscous_friction": 1e-3})
    with pytest.raises(ParamError, match=r"above B/4 = 25 rad/s"):
        apply_overrides(base, {"controller.inner_pole": 20.0, "controller.outer_pole": 2.0})
    apply_overrides(base, {"controller.inner_pole": 26.0, "controller.outer_pole": 2.0})  # runs


def test_an_unstable_emulated_loop_is_refused_and_pole_placement_runs_it() -> None:
    # p Ts = 0.9: the ZOH emulation's inner loop leaves the unit circle; the discrete design places it.
    over = {"controller.inner_pole": 450.0, "controller.discretisation": "emulation"}
    with pytest.raises(ParamError, match=r"discrete inner loop .* spectral radius"):
        apply_overrides(Config(), over)
    cfg = apply_overrides(Config(), {**over, "controller.discretisation": "pole-placement", "run.duration": 0.3})
    assert np.all(np.isfinite(simulate(cfg, seed=0).columns["u"]))


def test_the_plants_friction_substep_is_checked() -> None:
    # kc = c/(n^2 J) = 100/(1 * 1e-5) = 1e7: a rotor-link mode near 4.5e3 rad/s; at Ts = 10 ms the friction
    # sub-step Ts/32 = 0.31 ms times 4.5e3 is 1.4, beyond the Taylor step's 0.2.
    stiff = {"plant.stiffness": 100.0, "plant.gear_ratio": 1.0, "plant.motor_inertia": 1e-5}
    with pytest.raises(ParamError, match=r"sub-step") as err:
        apply_overrides(Config(), {**stiff, "run.sample_time": 1e-2, "controller.inner_pole": 95.0})
    assert err.value.key == "run.sample_time"


def test_a_refused_mid_run_change_changes_nothing() -> None:
    s = RunSession(apply_overrides(Config(), {"run.duration": 0.1}), seed=0)
    s.step()
    before = s.config
    with pytest.raises(ParamError, match="a3"):
        s.update_params({"plant.motor_inertia": 1e-7, "plant.viscous_friction": 0.1})
    assert s.config is before
    s.step()


# ---- random configurations over every key ----
_LONG = {"run.duration", "trajectory.move_time", "trajectory.start_time", "trajectory.dwell_time",
         "payload.change_time", "estimator.delta", "estimator.min_time"}  # fmt: skip


def _value(spec: ParamSpec) -> st.SearchStrategy[object]:
    if spec.kind == "bool":
        return st.booleans()
    if spec.kind == "choice":
        return st.sampled_from(spec.choices)
    lo, hi = float(spec.low or 0.0), float(spec.high or 0.0)
    if spec.key in _LONG:  # keep runs short: the test must stay well under a minute
        hi = min(hi, 0.12)
        lo = min(lo, hi)
    if spec.kind == "int":
        return st.integers(int(lo), int(min(hi, 3)))
    edges = st.sampled_from([lo, hi])
    uniform = st.floats(lo, hi)
    # log-uniform over ranges spanning decades: J = 1e-7 .. 1e-1 is where the overflow lived
    if lo > 0.0 and hi / lo > 100.0:
        logs = st.floats(math.log(lo), math.log(hi)).map(lambda v: min(max(math.exp(v), lo), hi))
        strategy = st.one_of(edges, uniform, logs)
    else:
        strategy = st.one_of(edges, uniform)
    return st.one_of(st.none(), strategy) if spec.optional else strategy


_CONFIGS = st.fixed_dictionaries({}, optional={key: _value(spec) for key, spec in PARAM_SPECS.items()})
# A run's cost here is its plan, not its length (10-240 samples): the outer-pole table, 40-370 solves of the
# noise model. Hypothesis mutates an example into near copies that keep the keys of its table (145 runs had 26
# tables, seed 1), so the examples share one PlanCache, as the server's runs do: a table is built once per value
# of its inputs (tuning.pole_table_key) and read by every run of that value. The same examples took 5.1-6.0 s of
# CPU against 6.9-9.1 s (hypothesis seeds 1-3, one BLAS thread, load 5).
_PLANS = PlanCache()


def _simulate(config: Config) -> RunResult:
    """:func:`flexarm_core.simulate` on the plan from :data:`_PLANS` (the same steps, the same shadow)."""
    session = RunSession(config, seed=0, plan=_PLANS.plan(config))
    for _ in range(round(config.run.duration / config.run.sample_time)):
        session.step()
    return result_with_shadow(session)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(overrides=_CONFIGS)
# the issue's configuration and one of the crashers a random scan of today's main found (OverflowError)
@example(overrides={"plant.motor_inertia": 1e-7, "plant.viscous_friction": 0.1})
# a subnormal encoder step (this test found it: theta_m / 5e-324 overflowed the encoder's rounding)
@example(overrides={"sensors.encoder_resolution": 5e-324})
@example(overrides={"plant.motor_inertia": 7.3e-7, "plant.viscous_friction": 0.42, "plant.coulomb_torque": 0.33,
                    "estimator.filter_wn": 500.0, "controller.adapt": False, "controller.outer_pole": 0.8})
def test_random_in_range_configurations_run_or_are_refused(overrides: dict[str, object]) -> None:
    overrides = {"run.duration": 0.1, **overrides}
    try:
        cfg = apply_overrides(Config(), overrides)
    except ParamError:
        return  # refused up front: the one allowed outcome besides running
    r = _simulate(cfg)  # any exception here fails the test
    for name in ("u", "theta_m", "theta_m_ref"):
        assert np.all(np.isfinite(r.columns[name])), name


def test_a_subnormal_encoder_step_is_refused_with_the_allowed_values() -> None:
    with pytest.raises(ParamError, match=r"sensors\.encoder_resolution.*neither 0.*allowed: 0, or 1e-12 to 0\.01 rad"):
        apply_overrides(Config(), {"sensors.encoder_resolution": 5e-324})
    assert apply_overrides(Config(), {"sensors.encoder_resolution": 0.0}).sensors.encoder_resolution == 0.0


def test_omegas_above_nyquist_are_refused() -> None:
    # Ts = 10 ms: pi/Ts = 314 rad/s; an arm above it (c = 100 N m, m = 1 g: 632 rad/s) is refused (a guess
    # cannot be: controller.omega0_initial stops at 200 rad/s)
    with pytest.raises(ParamError, match=r"Nyquist") as err:
        apply_overrides(Config(), {"run.sample_time": 1e-2, "plant.stiffness": 100.0, "plant.tip_mass": 1e-3})
    assert err.value.key == "plant.tip_mass"
    # and the plausible band, the cap on every accepted estimate, stays below it (supervisor.omega0_band)
    assert omega0_band(stiffness=100.0, length=0.5, sample_time=1e-2)[1] < math.pi / 1e-2


# ---- each refusal's words, pinned (check_feasible became a list of small checks without changing one) ----
_DESIGN_KEYS = "controller.inner_pole, controller.outer_pole, controller.omega0_initial, run.sample_time"
REFUSALS = [
    ({"sensors.encoder_resolution": 5e-324}, "sensors.encoder_resolution",
     "4.94066e-324 rad is neither 0 (an exact encoder) nor at least 1e-12 rad; allowed: 0, or 1e-12 to 0.01 rad"),
    ({"controller.inner_pole": 600.0}, "controller.inner_pole",
     "p * Ts must stay below 1 for the discrete loop; allowed up to 500 rad/s at Ts = 0.002 s"),
    ({"plant.motor_inertia": 1e-5, "plant.viscous_friction": 1e-3, "controller.inner_pole": 20.0,
      "controller.outer_pole": 2.0}, "controller.inner_pole",
     "a3 = 4p - B = -20 1/s must be positive (the inner controller's own pole, eq 38), with B = v/J = 100 1/s from"
     " plant.motor_inertia, plant.viscous_friction; allowed: controller.inner_pole above B/4 = 25 rad/s"),
    ({"plant.motor_inertia": 1e-7, "plant.viscous_friction": 0.1}, "controller.inner_pole",
     "a3 = 4p - B = -999620 1/s must be positive (the inner controller's own pole, eq 38), with B = v/J = 1e+06 1/s"
     " from plant.motor_inertia, plant.viscous_friction; no inner pole can (B/4 = 250000 rad/s is beyond the"
     " fastest allowed inner pole, 500 rad/s, from its range and p Ts <= 1); allowed: plant.viscous_friction below"
     " 0.0002 N m s at this plant.motor_inertia, or plant.motor_inertia above 5e-05 kg m^2 at this"
     " plant.viscous_friction"),
    ({"run.sample_time": 1e-2, "plant.stiffness": 100.0, "plant.tip_mass": 1e-3}, "plant.tip_mass",
     "omega0 = 632.456 rad/s is at or above the Nyquist frequency pi/Ts = 314.2 rad/s of run.sample_time = 0.01 s;"
     " allowed below 314.2 rad/s (or a shorter sample time)"),
    ({"plant.stiffness": 100.0, "plant.gear_ratio": 1.0, "plant.motor_inertia": 1e-5, "run.sample_time": 1e-2,
      "controller.inner_pole": 95.0}, "run.sample_time",
     "the simulated arm's fastest mode |lambda| = 3165 rad/s (from plant.motor_inertia, viscous_friction, stiffness,"
     " gear_ratio, length, tip_mass or payload.new_tip_mass) times its friction sub-step Ts/32 = 0.000313 s is"
     " 0.989; allowed up to 0.2 (sample time up to 0.00202 s), else the friction events are integrated wrongly"),
    ({"controller.inner_pole": 450.0, "controller.discretisation": "emulation"}, "controller.inner_pole",
     "the discrete inner loop as designed (emulation, poles at -450 and -10 rad/s, omega0 = 9 rad/s, Ts = 0.002 s)"
     f" is unstable: spectral radius 1.53479, allowed below 1; change {_DESIGN_KEYS} or controller.discretisation"),
    # two problems: the first check in check_feasible's order refuses (the encoder's step, then p Ts, a3, ...)
    ({"sensors.encoder_resolution": 5e-324, "plant.motor_inertia": 1e-7, "plant.viscous_friction": 0.1},
     "sensors.encoder_resolution", None),
    ({"plant.motor_inertia": 1e-7, "plant.viscous_friction": 0.1, "run.sample_time": 1e-2, "plant.stiffness": 100.0,
      "plant.tip_mass": 1e-3}, "controller.inner_pole", None),  # a3 before the Nyquist frequency
]  # fmt: skip


@pytest.mark.parametrize(("overrides", "key", "words"), REFUSALS)
def test_each_refusal_is_worded_as_before(overrides: dict[str, object], key: str, words: str | None) -> None:
    with pytest.raises(ParamError) as err:
        apply_overrides(Config(), overrides)
    assert err.value.key == key
    if words is not None:
        assert str(err.value) == f"{key}: {words}"

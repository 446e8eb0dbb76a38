"""PARAM_SPECS: every key parses its default; bad values are rejected naming key and range; all or nothing."""

from __future__ import annotations

import dataclasses
import math

import pytest

from flexarm_core import PARAM_SPECS, Config, ParamError, apply_overrides, config_to_flat

DEFAULT_FLAT = config_to_flat(Config())


@pytest.mark.parametrize("key", sorted(PARAM_SPECS))
def test_default_parses_and_lies_in_range(key: str) -> None:
    spec = PARAM_SPECS[key]
    default = DEFAULT_FLAT[key]
    assert spec.parse(default) == default or (default is None and spec.optional)
    if spec.kind in ("float", "int") and default is not None:
        assert spec.low is not None and spec.high is not None and spec.low <= default <= spec.high
        assert spec.parse(str(default)) == pytest.approx(default, rel=1e-15)  # the CLI's string form
    assert apply_overrides(Config(), {key: default}) == Config()


NUMERIC = sorted(k for k, s in PARAM_SPECS.items() if s.kind in ("float", "int"))


def _assert_names(err: pytest.ExceptionInfo[ParamError], key: str, *, with_range: bool = True) -> None:
    assert err.value.key == key and key in str(err.value)
    if with_range:
        assert PARAM_SPECS[key].describe_range() in str(err.value)


@pytest.mark.parametrize("key", NUMERIC)
@pytest.mark.parametrize("bad", ["below", "above", math.nan, math.inf, -math.inf, "nan", "inf", "abc", [1.0], True])
def test_bad_numbers_rejected(key: str, bad: object) -> None:
    spec = PARAM_SPECS[key]
    assert spec.low is not None and spec.high is not None
    value = {"below": spec.low - max(1.0, abs(spec.low)), "above": spec.high + max(1.0, abs(spec.high))}.get(
        bad if isinstance(bad, str) else "", bad
    )
    before = Config()
    with pytest.raises(ParamError) as err:
        apply_overrides(before, {key: value})
    _assert_names(err, key)
    assert before == Config()


@pytest.mark.parametrize("key", sorted(k for k, s in PARAM_SPECS.items() if s.kind == "bool"))
@pytest.mark.parametrize("bad", ["maybe", 2.0, None, "1.0"])
def test_bad_bools_rejected(key: str, bad: object) -> None:
    with pytest.raises(ParamError) as err:
        apply_overrides(Config(), {key: bad})
    _assert_names(err, key)


def test_int_key_rejects_fractions() -> None:
    with pytest.raises(ParamError) as err:
        apply_overrides(Config(), {"trajectory.moves": 2.5})
    _assert_names(err, "trajectory.moves")


def test_unknown_key_rejected() -> None:
    with pytest.raises(ParamError) as err:
        apply_overrides(Config(), {"plant.tip_mas": 0.03})
    assert err.value.key == "plant.tip_mas" and "plant.tip_mass" in str(err.value)  # lists the known keys


def test_issue_keys_exist() -> None:
    for key in (
        "plant.tip_mass",
        "plant.coulomb_torque",
        "plant.voltage_limit",
        "sensors.torque_noise_std",
        "sensors.encoder_resolution",
        "controller.omega0_initial",
        "controller.adapt",
        "estimator.delta",
    ):
        assert key in PARAM_SPECS and PARAM_SPECS[key].unit is not None


@pytest.mark.parametrize(
    "overrides",
    [
        {"plant.tip_mass": 0.05, "plant.voltage_limit": 1e9},  # good then bad value
        {"plant.tip_mass": 0.05, "no.such": 1},  # good then unknown key
        {"plant.tip_mass": 0.05, "controller.outer_pole": 20.0, "controller.inner_pole": 15.0},  # inconsistent
        {"controller.inner_pole": 5.0},  # slower than the outer pole
    ],
)
def test_all_or_nothing(overrides: dict[str, object]) -> None:
    base = apply_overrides(Config(), {"plant.tip_mass": 0.03})
    snapshot = dataclasses.asdict(base)
    with pytest.raises(ParamError):
        apply_overrides(base, overrides)
    assert dataclasses.asdict(base) == snapshot  # frozen, and nothing half-applied
    good = apply_overrides(base, {"plant.tip_mass": 0.05})
    assert good.plant.tip_mass == 0.05 and base.plant.tip_mass == 0.03

"""Every parameter whose definition says 0 turns its mechanism off really turns it off.

The keys are found in the definitions themselves (flexarm_core/config/param_groups.py: the one-line help or
the detail says "0 = off", "0 = none", "0 = never", "0 = no limit", "0 = exact", "0 = the fixed ...");
:data:`CASES` must name a run for each, so a new "0 = off" key without a test fails here. Each case is
a short run (fixed seed) where the mechanism acts at a value that makes it act (its default where
that acts there), and the same run with 0 where it does not: no refusal or event of that kind, and,
where the mechanism has further knobs, the same signals as a run with those knobs changed (off, they
cannot matter).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable

import numpy as np
import pytest

from flexarm_core import PARAM_SPECS, Config, RunResult, RunSession, apply_overrides, scenario_config, simulate
from flexarm_core import tip_mass_from_omega0 as tip_mass
from flexarm_core.config.params import config_to_flat
from flexarm_core.identify.acceptance import omega0_band
from tests.mechanisms_on import with_mechanisms

DEFAULTS = config_to_flat(Config())
ZERO_OFF = re.compile(r"\b0 = (off|none|never|no limit|exact|the fixed)\b|\b0: it ends at Delta")


def _keys_saying_zero_is_off() -> set[str]:
    """The keys whose help or detail (the field's metadata, docs/parameters.md) says 0 turns them off."""
    found = set()
    for group in dataclasses.fields(Config):
        for f in dataclasses.fields(group.default_factory):  # type: ignore[arg-type]
            key = f"{group.name}.{f.name}"
            if ZERO_OFF.search(f"{PARAM_SPECS[key].doc} {f.metadata.get('detail', '')}"):
                found.add(key)
    return found


def _verdicts(r: RunResult) -> list[str]:
    return [i["verdict"] for i in r.summary["identifications"]]


def _events(r: RunResult, kind: str) -> list[dict[str, object]]:
    return [e for e in r.events if e["type"] == kind]


def _same_signals(a: RunResult, b: RunResult) -> None:
    for name in ("theta_m", "gamma_coup", "theta_t_ref", "u", "omega0_used"):
        np.testing.assert_array_equal(a.columns[name], b.columns[name], err_msg=name)


def _run(config: Config, seed: int = 0, *, command_at: float | None = None) -> RunResult:
    """The run; with ``command_at`` [s] a re-identification commanded at that time (an operator's)."""
    session = RunSession(config, seed=seed)
    while not session.done:
        if command_at is not None and abs(session.t - command_at) < 1e-9:
            session.reidentify()
        session.step()
    return session.result()


def _fit_tolerance() -> None:
    # the case: paper-exp1 seed 1 identifies 15.21 rad/s for 15.20 (mechanisms on); 1e-3 refuses it as a
    # worse fit, and 0 used to refuse every estimate; off, it is accepted as with the widest tolerance
    base = with_mechanisms("paper-exp1")
    assert "worse_fit" in _verdicts(simulate(apply_overrides(base, {"estimator.fit_tolerance": 1e-3}), seed=1))
    off = simulate(apply_overrides(base, {"estimator.fit_tolerance": 0.0}), seed=1)
    assert "worse_fit" not in _verdicts(off) and off.summary["identifications"][0]["accepted"], _verdicts(off)
    assert off.summary["identifications"][0]["omega0_estimate"] == pytest.approx(15.21, abs=0.005)
    _same_signals(off, simulate(apply_overrides(base, {"estimator.fit_tolerance": 1.0}), seed=1))


def _max_sd() -> None:
    # 5x noise on a 26 rad/s arm: the default 0.005 refuses the first identification as imprecise (seed 1)
    base = apply_overrides(with_mechanisms("paper-exp1"), {"sensors.torque_noise_std": 5e-5,
                                                            "plant.tip_mass": tip_mass(26.0)})  # fmt: skip
    assert _verdicts(simulate(base, seed=1))[0] == "imprecise"
    off = simulate(apply_overrides(base, {"estimator.max_sd": 0.0}), seed=1)
    assert "imprecise" not in _verdicts(off), _verdicts(off)


def _min_excitation() -> None:
    # a re-identification commanded at rest (1.6 s; the move ended at 1 s) is refused: no excitation
    base = apply_overrides(with_mechanisms("paper-exp1"), {"run.duration": 2.5})
    assert _verdicts(_run(base, 4, command_at=1.6))[-1] == "no_excitation"
    off = _run(apply_overrides(base, {"estimator.min_excitation": 0.0}), 4, command_at=1.6)
    assert "no_excitation" not in _verdicts(off), _verdicts(off)


def _conditioning() -> None:
    # a re-identification commanded near the move's end: its denominator falls away from its peak, and the
    # candidates there are withheld (NaN); with 0 every positive in-band quotient from min_time on is reported
    base = with_mechanisms("paper-exp1")

    def withheld(r: RunResult) -> int:
        c = r.columns
        with np.errstate(divide="ignore", invalid="ignore"):
            q = c["estimator_num"] / c["estimator_den"]
        ident = r.summary["identifications"][-1]  # the commanded one, judged from min_time on; at its last
        # sample it ended (failed: no value shown), so that sample is not a withheld candidate
        h = base.run.sample_time
        late = (c["t"] > ident["t_start"] + base.estimator.min_time + 0.5 * h) & (c["t"] < ident["t_update"] - 0.5 * h)
        p = base.plant
        lo, hi = omega0_band(stiffness=p.stiffness, length=p.length, sample_time=base.run.sample_time)
        return int(np.sum(late & (q >= lo * lo) & (q <= hi * hi) & np.isnan(c["omega0_estimate"])))

    assert withheld(_run(apply_overrides(base, {"estimator.conditioning": 0.9}), 0, command_at=0.9)) > 0
    assert withheld(_run(apply_overrides(base, {"estimator.conditioning": 0.0}), 0, command_at=0.9)) == 0


def _settle_extension() -> None:
    # Delta = 0.12 s cannot have settled (min_time 0.1 s + settle_window 0.05 s): the default 0.5 s goes on past it
    default = DEFAULTS["estimator.settle_extension"]  # the paper presets set 0
    base = apply_overrides(with_mechanisms("paper-exp1"), {"estimator.delta": 0.12, "run.duration": 1.0,
                                                            "estimator.settle_extension": default})  # fmt: skip
    assert simulate(base, seed=0).summary["identifications"][0]["t_update"] > 0.12 + 1e-9
    off = simulate(apply_overrides(base, {"estimator.settle_extension": 0.0}), seed=0)
    assert off.summary["identifications"][0]["t_update"] == pytest.approx(0.12, abs=1e-12)


def _max_noise_voltage() -> None:
    # the softest arm's guess (2.6 rad/s): the 2.5 V limit lowers the outer pole from 10 rad/s; 0 keeps it
    base = apply_overrides(Config(), {"plant.tip_mass": 1.0, "controller.omega0_initial": 2.6})
    pole = {v: RunSession(apply_overrides(base, {"controller.max_noise_voltage": v}), seed=0).controller.outer.gains.g2
            for v in (2.5, 0.0)}  # fmt: skip
    assert pole[2.5] < 3.0 * 10.0 - 1.0 and pole[0.0] == 3.0 * base.controller.outer_pole, pole


def _known_shadow_max() -> None:
    # the replay with omega0 known reports each move's ratio to it; 0: no replay, no ratio
    short = apply_overrides(scenario_config("paper-exp1"), {"run.duration": 1.2})
    assert simulate(short, seed=0).summary["simulation_only"]["known_omega0"] is not None
    off = simulate(apply_overrides(short, {"run.known_shadow_max": 0.0}), seed=0)
    assert off.summary["simulation_only"]["known_omega0"] is None, off.summary["simulation_only"]["known_omega0"]


def _encoder_resolution() -> None:
    # the encoder's step: every reading a multiple of it; 0: exact readings, off that grid
    q = DEFAULTS["sensors.encoder_resolution"]
    short = apply_overrides(scenario_config("paper-exp1"), {"run.duration": 0.3})
    on = simulate(short, seed=0).columns["theta_m"]
    assert np.allclose(on / q, np.round(on / q), rtol=0.0, atol=1e-6)
    off = simulate(apply_overrides(short, {"sensors.encoder_resolution": 0.0}), seed=0).columns["theta_m"]
    assert np.mean(np.abs(off / q - np.round(off / q)) > 1e-3) > 0.9


def _provisional_start() -> None:
    # the move at once: from 0.12 s into its identification (the default) the running estimate retunes; 0: never
    base = apply_overrides(Config(), {"run.duration": 0.4, "controller.provisional_start": 0.12})
    assert _events(simulate(base, seed=0), "omega0_provisional")
    off = apply_overrides(base, {"controller.provisional_start": 0.0})
    r = simulate(off, seed=0)
    assert not _events(r, "omega0_provisional")
    _same_signals(r, simulate(apply_overrides(off, {"controller.provisional_period": 0.05}), seed=0))


def _hold_significance() -> None:
    # bench_trust's stale acceptance (tests/core/test_stale_acceptance.py): held at 3, the window that the payload
    # change of 3.7 s cut ends changed; at 0 its estimate of the arm before the change, 40 % off, is accepted
    from tests.core.test_stale_acceptance import stale_case

    assert "changed" in _verdicts(simulate(stale_case(), seed=16))
    off = simulate(stale_case(**{"estimator.hold_significance": 0.0}), seed=16)
    cut = [i for i in off.summary["identifications"] if i["t_start"] < 3.7 <= (i["t_update"] or 0.0)]
    assert [i["verdict"] for i in cut] == ["accept"] and cut[0]["omega0_estimate"] == pytest.approx(59.83, abs=0.01)


CASES: dict[str, Callable[[], None]] = {
    "estimator.fit_tolerance": _fit_tolerance,
    "estimator.hold_significance": _hold_significance,
    "estimator.max_sd": _max_sd,
    "estimator.min_excitation": _min_excitation,
    "estimator.conditioning": _conditioning,
    "estimator.settle_extension": _settle_extension,
    "controller.max_noise_voltage": _max_noise_voltage,
    "controller.provisional_start": _provisional_start,
    "run.known_shadow_max": _known_shadow_max,
    "sensors.encoder_resolution": _encoder_resolution,
}


def test_every_zero_is_off_key_has_a_case() -> None:
    assert _keys_saying_zero_is_off() == set(CASES)


@pytest.mark.parametrize("key", sorted(CASES))
def test_zero_turns_the_mechanism_off(key: str) -> None:
    CASES[key]()

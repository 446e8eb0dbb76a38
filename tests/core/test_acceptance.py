"""Acceptance of an identified omega0 (issue 9, findings 1 and 6, defect 3): right, or failed with a reason.

The truth is the simulation's (``omega0_true``), which the controller never sees.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexarm_core import Config, RunSession, apply_overrides, scenario_config, simulate
from flexarm_core.batch.sweep import omega0_range as sweep_omega0_range
from flexarm_core.config.params import PARAM_SPECS
from flexarm_core.identify.acceptance import (
    BAND_MARGIN,
    Verdict,
    excited,
    fits,
    omega0_band,
    omega0_range,
    plausible,
    settled,
    verdict,
)
from flexarm_core.identify.precision import precise
from tests.mechanisms_on import with_mechanisms
from tests.unheld import payload_unheld

OFF = 0.02  # "more than 2 % off the truth": the error issue 9 forbids in an accepted estimate
RUN_ENDED = "the run ended before the identification finished"

# Finding 1: accepted on today's main at 3.058 (true 2.53), 3.002 (true 2.83), 41.08 (true 178.9).
FINDING_1 = [
    {"plant.tip_mass": 1.0},
    {"plant.tip_mass": 0.8},
    {"plant.stiffness": 8.0, "plant.tip_mass": 0.001, "controller.omega0_initial": 150.0},
]


def _check_identifications(summary: dict, *, initial: float, used: np.ndarray, truth: np.ndarray) -> None:
    """Every identification that ended is accepted within OFF of the truth or failed with a reason;
    the controller never runs on an omega0 other than its guess or one within OFF of the truth."""
    for ident in summary["identifications"]:
        if ident["t_update"] is None:
            continue
        if ident["accepted"]:
            assert abs(ident["omega0_estimate"] / ident["simulation_only"]["omega0_true"] - 1.0) <= OFF, ident
        else:
            assert isinstance(ident["failure"], str) and ident["failure"], ident
    assert np.all((used == initial) | (np.abs(used / truth - 1.0) <= OFF))


def test_band_is_the_tip_mass_range() -> None:
    spec = PARAM_SPECS["plant.tip_mass"]
    assert spec.low is not None and spec.high is not None
    for c, length in ((1.6, 0.5), (8.0, 0.5), (0.5, 1.3)):
        # eq 5 by hand: omega0 = sqrt(c / (m L^2)), the heaviest tip mass giving the lowest omega0
        lo, hi = math.sqrt(c / (spec.high * length**2)), math.sqrt(c / (spec.low * length**2))
        assert omega0_range(stiffness=c, length=length) == pytest.approx((lo, hi), rel=1e-15)
        band = omega0_band(stiffness=c, length=length)
        assert band == pytest.approx((lo * (1 - BAND_MARGIN), hi * (1 + BAND_MARGIN)), rel=1e-15)
        config = apply_overrides(Config(), {"plant.stiffness": c, "plant.length": length})
        assert sweep_omega0_range(config) == omega0_range(stiffness=c, length=length)  # one definition
        assert RunSession(config).controller.estimator.band == band  # the one the estimator judges with
    # the ends of the default range (2.53 and 80 rad/s) are inside; today's [3, 100] left out 2.53-3
    lo, hi = omega0_band(stiffness=1.6, length=0.5)
    assert lo < apply_overrides(Config(), {"plant.tip_mass": 1.0}).plant.omega0 < 3.0
    assert hi < 100.0


@pytest.mark.parametrize("method", ["algebraic", "svf-ls"])
@pytest.mark.parametrize("overrides", FINDING_1, ids=["tip-1kg", "tip-0.8kg", "stiff-8"])
def test_off_nominal_identification_is_right_or_fails(overrides: dict[str, object], method: str) -> None:
    # the nominal reference: the defaults' provisional retunes set the omega0 in use before an identification is
    # accepted, by design (tests/core/test_replan.py); this checks what the acceptance lets through
    config = apply_overrides(Config(), {**overrides, "estimator.method": method, "controller.replan": False,
                                        "controller.provisional_start": 0.0})  # fmt: skip
    for seed in (0, 1):
        r = simulate(config, seed=seed)
        c = r.columns
        _check_identifications(
            r.summary, initial=config.controller.omega0_initial, used=c["omega0_used"], truth=c["omega0_true"]
        )


@pytest.mark.parametrize("method", ["algebraic", "svf-ls"])
def test_reidentification_at_the_end_of_a_move_is_right_or_fails(method: str) -> None:
    """Commanded 0.1 and 0.05 s before the move ends (1 s): today's main accepted 15.58-16.00 for 15.2
    (algebraic) and 9.3-9.7 (svf-ls); the window's energy is in its first tenth (finding 2's peak rule)."""
    config = apply_overrides(with_mechanisms("paper-exp1"), {"estimator.method": method})
    for t_command in (0.9, 0.95):
        for seed in (0, 1):
            session = RunSession(config, seed=seed)
            while not session.done:
                if session.steps == round(t_command / config.run.sample_time):
                    session.reidentify()
                session.step()
            r = session.result()
            assert r.summary["identifications"][-1]["reason"] == "command"
            c = r.columns
            _check_identifications(r.summary, initial=9.0, used=c["omega0_used"], truth=c["omega0_true"])


def test_run_ending_mid_reidentification_reports_failed() -> None:
    """Finding 6: the payload change at 2.2 s starts a re-identification (~2.32 s) that the end at 2.4 s cuts."""
    config = payload_unheld({"run.duration": 2.4})
    session = RunSession(config, seed=3)
    while not session.done:
        session.step()
    assert session.out.estimator_status in ("ready", "not_ready")  # still identifying at the last sample
    r = session.result()
    last = r.summary["identifications"][-1]
    assert last["reason"] == "residual" and last["t_start"] > 2.2
    assert last["failure"] == RUN_ENDED and last["verdict"] == "run_ended"
    assert last["omega0_estimate"] is None and not last["accepted"]
    assert session.out.estimator_status == "failed" and math.isnan(session.out.omega0_estimate)
    assert any(e["type"] == "identification_failed" and e["reason"] == RUN_ENDED for e in r.summary["events"])
    assert r.summary["omega0_final"] == r.summary["identifications"][0]["omega0_estimate"]  # the last good one
    assert session.result().summary["identifications"] == r.summary["identifications"]  # closing is idempotent


def test_auto_reidentify_follows_adapt_changed_mid_run() -> None:
    """Defect 3: with adaptation switched off at 1 s, the payload change at 2.2 s must not re-identify."""
    session = RunSession(scenario_config("payload-change"), seed=0)
    assert session.controller.auto_reidentify
    while not session.done:
        if session.steps == 500:  # t = 1.0 s
            session.update_params({"controller.adapt": False})
        session.step()
    assert not session.controller.auto_reidentify
    idents = session.result().summary["identifications"]
    assert [i["reason"] for i in idents] == ["start"], idents
    session.controller.adapt = True  # what RunSession._apply_params does for a PATCH back on
    assert session.controller.auto_reidentify


_floats = st.one_of(st.floats(-1e6, 1e6), st.just(math.nan))


@settings(max_examples=200, deadline=None)
@given(
    values=st.lists(st.tuples(_floats, _floats, _floats, _floats), min_size=1, max_size=8),
    flags=st.lists(st.tuples(*[st.booleans()] * 7), min_size=8, max_size=8),
    lo=st.floats(0.1, 50.0),
    span=st.floats(0.0, 100.0),
    tolerance=st.floats(0.0, 0.5),
    samples=st.integers(0, 1000),
    final=st.booleans(),
    early=st.booleans(),
)
def test_supervisor_gives_the_same_answer_on_floats_and_arrays(
    values: list[tuple[float, float, float, float]],
    flags: list[tuple[bool, bool, bool, bool, bool, bool, bool]],
    lo: float,
    span: float,
    tolerance: float,
    samples: int,
    final: bool,
    early: bool,
) -> None:
    """The batch engine judges (B,) arrays with the functions a single run calls on floats."""
    hi = lo + span
    a, b, c, d = (np.array(col) for col in zip(*values, strict=True))
    with np.errstate(all="ignore"):
        arrays = {
            "plausible": plausible(a, lo, hi),
            "settled": settled(a, b, tolerance=tolerance),
            "excited": excited(c, samples, c_over_n=0.032, threshold=tolerance),
            "fits": fits(a, c, d, tolerance=tolerance),
            "precise": precise(c, d, limit=tolerance),
        }
    for i, (x, y, z, w) in enumerate(values):
        assert bool(plausible(x, lo, hi)) == arrays["plausible"][i]
        assert bool(settled(x, y, tolerance=tolerance)) == arrays["settled"][i]
        assert bool(excited(z, samples, c_over_n=0.032, threshold=tolerance)) == arrays["excited"][i]
        assert bool(fits(x, z, w, tolerance=tolerance)) == arrays["fits"][i]
        assert bool(precise(z, w, limit=tolerance)) == arrays["precise"][i]
    e, p, s, q, r, f, d = (np.array(col) for col in zip(*flags, strict=True))
    codes = verdict(final=final, early_update=early, excited=e, plausible=p, settled=s, precise=q, recent=r, fits=f,
                    doubted=d)  # fmt: skip
    for i, (ei, pi, si, qi, ri, fi, di) in enumerate(flags):
        code = Verdict(int(verdict(
            final=final, early_update=early, excited=ei, plausible=pi, settled=si, precise=qi, recent=ri, fits=fi,
            doubted=di,
        )))  # fmt: skip
        assert code == codes[i]
        if ei and pi and si and qi and ri and fi and not di and (final or early):
            assert code is Verdict.ACCEPT
        elif ei and pi and si and qi and not ri and (final or early):
            assert code is Verdict.CHANGED  # the latest data contradict an otherwise good candidate: ends now
        elif ei and pi and si and qi and ri and di and final:
            assert code is Verdict.CHANGED  # they still doubted it at the end
        elif not final:  # (a candidate the latest data only doubt is held: the window goes on)
            assert code is Verdict.CONTINUE
        else:
            assert code is not Verdict.ACCEPT and code is not Verdict.CONTINUE

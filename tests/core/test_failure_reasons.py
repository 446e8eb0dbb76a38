"""The words of each failed identification's reason, pinned: a user reads them (the summary's ``failure``,
the events, the dashboard), and ``acceptance.explain`` was rewritten as a table without changing one.

Through ``judge.failure_reason``, what the estimator calls, so the derived figures (the excitation's RMS,
the least-squares omega0, the relative spread) and their formats are pinned too. Distinct digits in
every input so each format (``.3g``, ``.4g``, ``.2%``) shows in the text.
"""

from __future__ import annotations

import math

import pytest

from flexarm_core.config.params import EstimatorParams
from flexarm_core.identify.acceptance import Verdict
from flexarm_core.identify.judge import failure_reason

# sum_pp = 4.1234 over 100 samples, c/n = 0.5: excitation 0.5 sqrt(4.1234/100) = 0.102 N m; least squares
# sqrt(400/4.1234) = 9.849 rad/s; spread sqrt(4.4)/(2 * 100) = 1.05 % (var(w^2) 4.4 at w^2 = 100)
_BASE = {"value": 12.3456, "band": (2.51234, 81.6789), "sum_ap": 400.0, "sum_pp": 4.1234, "samples": 100,
         "c_over_n": 0.5, "variance": 4.4, "w_sq": 100.0, "in_use": 14.1234, "recent": "RECENT"}  # fmt: skip
_STAYS = "; the omega0 in use (14.12 rad/s) stays"
_CHANGED = (
    "the latest data contradict the estimate 12.35 rad/s: RECENT; the arm changed during the window (a payload"
    " change?), so the window's estimate is not the arm's now"
)
_WORSE = (
    "the estimate 12.35 rad/s does not explain the window's data: a least-squares fit of the link equation over the"
    " window gives {} rad/s (allowed: omega0^2 within estimator.fit_tolerance = 0.02)"
)
CASES = [
    (Verdict.NO_EXCITATION, {},
     "insufficient excitation: the coupling torque low-passed by F(s) had an RMS of 0.102 N m over the window,"
     " below estimator.min_excitation = 2e-05 N m (did the arm move?)"),
    (Verdict.IMPLAUSIBLE, {},  # in the band: plausible, but too early
     "no estimate before the freeze: estimator.min_time is not shorter than estimator.delta"),
    (Verdict.IMPLAUSIBLE, {"value": math.nan},
     "no plausible estimate at the freeze: the estimator's quotient was ill-conditioned or negative (a zero"
     " crossing of its filtered signals, or data that do not fit the link model)"),
    (Verdict.IMPLAUSIBLE, {"value": 90.12345},
     "the estimate 90.12 rad/s is outside the plausible band [2.51, 81.7] rad/s (the omega0 that the"
     " plant.tip_mass range allows with this stiffness and length)"),
    (Verdict.NOT_SETTLED, {},
     "the estimate did not settle: it must stay within 0.20% over the last 0.05 s before the freeze; it was"
     " 12.35 rad/s at the freeze"),
    (Verdict.IMPRECISE, {},
     "the data do not determine omega0 well enough: the window's fit of the link equation is uncertain by 1.05%"
     " (one standard deviation, from the strain gauge's noise measured over the window), more than"
     " estimator.max_sd = 0.50%; the estimate was 12.35 rad/s (more motion or less noise gives a more precise"
     " window)"),
    (Verdict.CHANGED, {}, _CHANGED + _STAYS),
    (Verdict.CHANGED, {"in_use": math.nan}, _CHANGED),
    (Verdict.WORSE_FIT, {}, _WORSE.format("9.849") + _STAYS),
    (Verdict.WORSE_FIT, {"in_use": math.nan}, _WORSE.format("9.849")),
    (Verdict.WORSE_FIT, {"sum_ap": -1.0}, _WORSE.format("nan") + _STAYS),  # the window has no fit
    (Verdict.RUN_ENDED, {}, "the run ended before the identification finished"),
    (Verdict.RESTARTED, {}, "a new identification was started before this one finished"),
]  # fmt: skip


@pytest.mark.parametrize(("code", "change", "words"), CASES)
def test_each_failure_is_worded_as_before(code: Verdict, change: dict[str, object], words: str) -> None:
    assert failure_reason(code, params=EstimatorParams(), **{**_BASE, **change}) == words  # type: ignore[arg-type]


def test_every_failure_code_has_its_words_and_the_others_are_refused() -> None:
    worded = {code for code, _, _ in CASES}
    assert worded == set(Verdict) - {Verdict.ACCEPT, Verdict.CONTINUE}
    for code in (Verdict.ACCEPT, Verdict.CONTINUE):
        with pytest.raises(ValueError, match="is not a failure"):
            failure_reason(code, params=EstimatorParams(), **_BASE)  # type: ignore[arg-type]

"""A scenario's description says what its run does (issue 11, finding 4: fixed-omega0 said the tip
oscillates; it creeps)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from flexarm_core import scenario_config, simulate
from flexarm_core.config.scenarios import SCENARIOS


@pytest.mark.parametrize("seed", [0, 1])
def test_fixed_omega0_creeps_as_its_text_says(seed: int) -> None:
    text = SCENARIOS["fixed-omega0"].description
    assert "oscillat" not in text.replace("no oscillation", "")
    r = simulate(scenario_config("fixed-omega0"), seed=seed)
    c = r.columns
    t, e = c["t"], c["theta_t_true"] - c["theta_t_ref"]
    move = t < 1.0  # the first move: 0 to 1 s
    # "leads ... by up to 0.105 rad, then lags it by up to 0.076 rad": measured 0.105 and -0.076 rad
    # (seeds 0-3 agree to 1e-4); the text rounds them, the bounds are the rounding's
    assert 0.095 <= e[move].max() <= 0.11 and -0.085 <= e[move].min() <= -0.07
    # "creeps back over the second after it": 8 mrad at most in its second half, 1.3 mrad at the end
    assert np.abs(e[(t >= 1.5) & (t < 2.0)]).max() < 0.01
    # "no oscillation": smoothed over 20 ms (above the gauge noise), where the error is above 2 mrad
    # its sign changes once (lag, then lead); the link's 15 rad/s ringing would change it ~10 times
    smooth = np.convolve(e[t < 2.0], np.ones(10) / 10, mode="valid")
    big = smooth[np.abs(smooth) > 2e-3]
    assert int(np.sum(np.diff(np.sign(big)) != 0)) == 1


#: "the tip leads the move by up to 0.105 rad at 0.44 s, then lags it by up to 0.076 rad at 0.85 s"
CLAIM = re.compile(r"tip (leads|lags) the move by up to ([0-9.]+) rad at ([0-9.]+) s, then (leads|lags) it by up to"
                   r" ([0-9.]+) rad at ([0-9.]+) s")  # fmt: skip


def _decimals(x: str) -> int:
    return len(x.partition(".")[2])


@pytest.mark.parametrize("seed", [0, 1])
def test_fixed_omega0_text_says_which_way_the_tip_is_off_first(seed: int) -> None:
    """The text's lead and lag, their order, sizes and times, against a run: the tip leads first."""
    m = CLAIM.search(SCENARIOS["fixed-omega0"].description)
    assert m is not None, "the fixed-omega0 text no longer states the lead and the lag with their times"
    first, size1, t1, second, size2, t2 = m.groups()
    cfg = scenario_config("fixed-omega0")
    c = simulate(cfg, seed=seed).columns
    t = c["t"]
    move = t < cfg.trajectory.move_time
    # ahead of the reference in the move's direction (+1 rad here) = leads
    ahead = ((c["theta_t_true"] - c["theta_t_ref"]) * np.sign(cfg.trajectory.amplitude))[move]
    k_lead, k_lag = int(np.argmax(ahead)), int(np.argmin(ahead))
    measured = {"leads": (float(ahead[k_lead]), float(t[k_lead])), "lags": (float(-ahead[k_lag]), float(t[k_lag]))}
    assert (first, second) == (("leads", "lags") if k_lead < k_lag else ("lags", "leads"))
    for word, size, when in ((first, size1, t1), (second, size2, t2)):
        got_size, got_t = measured[word]
        # the text rounds: within half a unit of its last digit (seeds 0-3 agree to 1e-4 rad and to one 2 ms
        # sample, well inside it: measured 0.1046 rad at 0.438 s and 0.0759 rad at 0.850 s)
        assert abs(got_size - float(size)) <= 0.5 * 10.0 ** -_decimals(size) + 1e-12, (word, got_size, size)
        assert abs(got_t - float(when)) <= 0.5 * 10.0 ** -_decimals(when) + 1e-12, (word, got_t, when)

"""A scenario's description says what its run does (issue 11, finding 4: fixed-omega0 said the tip
oscillates; it creeps)."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_core import scenario_config, simulate
from flexarm_core.scenarios import SCENARIOS


@pytest.mark.parametrize("seed", [0, 1])
def test_fixed_omega0_creeps_as_its_text_says(seed: int) -> None:
    text = SCENARIOS["fixed-omega0"].description
    assert "oscillat" not in text.replace("no oscillation", "")
    r = simulate(scenario_config("fixed-omega0"), seed=seed)
    c = r.columns
    t, e = c["t"], c["theta_t_true"] - c["theta_t_ref"]
    move = t < 1.0  # the first move: 0 to 1 s
    # "lags ... by up to 0.1 rad, then leads it by up to 0.08 rad": measured 0.105 and -0.076 rad
    # (seeds 0-3 agree to 1e-4); the text rounds them, the bounds are the rounding's
    assert 0.095 <= e[move].max() <= 0.11 and -0.085 <= e[move].min() <= -0.07
    # "creeps back over the second after it": 8 mrad at most in its second half, 1.3 mrad at the end
    assert np.abs(e[(t >= 1.5) & (t < 2.0)]).max() < 0.01
    # "no oscillation": smoothed over 20 ms (above the gauge noise), where the error is above 2 mrad
    # its sign changes once (lag, then lead); the link's 15 rad/s ringing would change it ~10 times
    smooth = np.convolve(e[t < 2.0], np.ones(10) / 10, mode="valid")
    big = smooth[np.abs(smooth) > 2e-3]
    assert int(np.sum(np.diff(np.sign(big)) != 0)) == 1

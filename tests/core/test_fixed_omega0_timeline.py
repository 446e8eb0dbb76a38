"""Fig. 6's fixed-omega0 comparison runs on the reference timeline of the run it is compared with.

Both loops start their moves on the schedule; the fixed loop never identifies, so it never re-plans: its
``theta_t_ref`` is the nominal reference, which the adaptive run's re-planned one rejoins after each update."""

from __future__ import annotations

import numpy as np

from flexarm_core import apply_overrides, scenario_config, simulate
from flexarm_core.run.from_request import requested_reference
from flexarm_core.run.known_shadow import fixed_omega0_columns


def test_the_comparison_moves_when_the_run_does_on_the_nominal_reference() -> None:
    config = apply_overrides(scenario_config("payload-change"), {"run.known_shadow_max": 0.0})
    run = simulate(config, seed=0)
    fixed = fixed_omega0_columns(config, 0)
    c = run.columns
    np.testing.assert_array_equal(fixed["t"], c["t"])
    # its reference is the nominal one, bit for bit (the same trajectory code, nothing re-planned)
    nominal = requested_reference(config.trajectory, c["t"])
    np.testing.assert_array_equal(fixed["theta_t_ref"], nominal)
    # the run's re-planned reference leaves it at an update and rejoins it: equal at the moves' starts and ends
    k = np.searchsorted(c["t"], [m["t_start"] - 1e-9 for m in run.summary["moves"]])
    np.testing.assert_array_equal(c["theta_t_ref"][k], nominal[k])
    assert [m["t_start"] for m in run.summary["moves"]] == [0.0, 1.5, 3.0, 4.5]  # on the schedule
    # and the trace is the fixed loop's own: omega0 stays at the guess where the run identified 15.2 rad/s
    assert np.all(fixed["omega0_used"] == config.controller.omega0_initial)
    assert not np.array_equal(fixed["theta_t_true"], c["theta_t_true"])

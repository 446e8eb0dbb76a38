"""Fig. 6's fixed-omega0 comparison runs on the reference timeline of the run it is compared with.

A loop that does not adapt never identifies, so it held nothing: in a payload-change run (its first move held
1.5 s for a probe, the one after the change held until the retune settles) its moves started 1.5 s ahead of the
adaptive run's, on a reference of its own. :func:`fixed_omega0_columns` replays the run's holds."""

from __future__ import annotations

import numpy as np

from flexarm_core import apply_overrides, scenario_config, simulate
from flexarm_core.config.params import Config
from flexarm_core.control.trajectory import Hold
from flexarm_core.run.known_shadow import fixed_omega0_columns


def move_starts(t: np.ndarray, ref: np.ndarray, config: Config, *, moves: int | None = None) -> list[float]:
    """Run time [s] each move of the reference starts: the last sample at exactly its rest level before it
    is halfway to its target (a hold's probe, trajectory.hold_probe, never goes that far)."""
    p = config.trajectory
    starts: list[float] = []
    level, rest = 0.0, 0  # the rest level and the first sample at it
    for i in range(p.moves if moves is None else moves):
        target = p.amplitude if i % 2 == 0 else 0.0
        half = rest + int(np.flatnonzero(np.abs(ref[rest:] - level) >= 0.5 * abs(target - level))[0])
        starts.append(float(t[rest + int(np.flatnonzero(ref[rest:half] == level)[-1])]))
        rest, level = half + int(np.flatnonzero(ref[half:] == target)[0]), target
    return starts


def test_the_comparison_moves_when_the_run_does_on_its_reference() -> None:
    config = apply_overrides(scenario_config("payload-change"), {"run.known_shadow_max": 0.0})
    run = simulate(config, seed=0)
    holds = [Hold(**h) for h in run.summary["holds"]]
    assert [h.move for h in holds] == [0, 2]  # the first move and the one after the change: both held
    fixed = fixed_omega0_columns(config, 0, holds=holds)
    c = run.columns
    np.testing.assert_array_equal(fixed["t"], c["t"])
    # the same reference, bit for bit: the same trajectory code with the same holds inserted at the same samples
    np.testing.assert_array_equal(fixed["theta_t_ref"], c["theta_t_ref"])
    starts = move_starts(c["t"], c["theta_t_ref"], config)
    assert starts == [m["t_start"] for m in run.summary["moves"]]  # the helper reads the summary's starts
    assert move_starts(fixed["t"], fixed["theta_t_ref"], config) == starts
    # and the trace is the fixed loop's own: omega0 stays at the guess where the run identified 15.2 rad/s
    assert np.all(fixed["omega0_used"] == config.controller.omega0_initial)
    assert not np.array_equal(fixed["theta_t_true"], c["theta_t_true"])


def test_without_the_holds_it_would_move_ahead() -> None:
    """What the comparison was: the same loop without the run's holds starts its first move at 0, 1.5 s early."""
    config = apply_overrides(scenario_config("payload-change"), {"run.known_shadow_max": 0.0, "run.duration": 3.0})
    unheld = fixed_omega0_columns(config, 0)
    assert move_starts(unheld["t"], unheld["theta_t_ref"], config, moves=1) == [0.0]
    held = fixed_omega0_columns(config, 0, holds=[Hold(**simulate(config, seed=0).summary["holds"][0])])
    assert move_starts(held["t"], held["theta_t_ref"], config, moves=1) == [1.5]

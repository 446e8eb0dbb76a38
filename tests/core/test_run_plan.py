"""The run plan (flexarm_core.control.plan): prepared once, passed in, the same run wherever it is prepared."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from flexarm_core import Config, RunSession, apply_overrides
from flexarm_core.control.plan import PlanCache, plan_change, prepare_run
from flexarm_core.control.tuning import pole_table

# the defaults (noise-voltage limit on: the plan has a table), a short run with a retune in it
CONFIG = apply_overrides(Config(), {"run.duration": 1.2})


def _columns(session: RunSession) -> dict[str, np.ndarray]:
    while not session.done:
        session.step()
    return session.result().columns


def test_a_run_on_a_shipped_plan_is_the_run_that_prepares_its_own() -> None:
    """The server prepares the plan in one process and the loop runs it in another (pickled on the way):
    the columns are those of a run that prepared its own, bit for bit."""
    plan = prepare_run(CONFIG)
    assert plan.pole_table is not None and plan.serves(CONFIG)
    shipped = pickle.loads(pickle.dumps(plan))
    own = _columns(RunSession(CONFIG, seed=4))
    given = RunSession(CONFIG, seed=4, plan=shipped)
    assert given.plan is shipped
    cols = _columns(given)
    assert len(np.unique(own["omega0_used"])) > 1  # a retune happened: it read the shipped table
    for name, column in own.items():
        assert np.array_equal(column, cols[name], equal_nan=True), name


def test_a_plan_for_another_configuration_is_refused() -> None:
    plan = prepare_run(CONFIG)
    other = apply_overrides(CONFIG, {"controller.outer_pole": 8.0})
    with pytest.raises(ValueError, match="another configuration"):
        RunSession(other, seed=0, plan=plan)
    guess = apply_overrides(CONFIG, {"controller.omega0_initial": 12.0})  # same table, another start
    assert not plan.serves(guess) and plan.serves_change(guess)


def test_one_table_serves_every_payload_and_a_change_gets_its_own() -> None:
    plan = prepare_run(CONFIG)
    heavier = apply_overrides(CONFIG, {"plant.tip_mass": 0.05})
    assert plan.serves(heavier)  # the tip mass is in no key
    other_start = apply_overrides(heavier, {"controller.omega0_initial": 12.0})
    reused = prepare_run(other_start, reuse=plan)
    assert reused.pole_table is plan.pole_table and reused.start == (12.0,)
    noisier = apply_overrides(CONFIG, {"sensors.torque_noise_std": 2.0 * CONFIG.sensors.torque_noise_std})
    changed = plan_change(plan, noisier)
    assert changed.pole_table is not None and changed.pole_table.serves(noisier)
    assert changed.start == plan.start and changed.outer == plan.outer  # the start is past: it stays
    table = pole_table(noisier)
    assert table is not None and np.array_equal(changed.pole_table.log_pole, table.log_pole)
    with pytest.raises(ValueError):  # a table is a value the runs share: read-only
        changed.pole_table.log_pole[0] = 0.0


def test_a_plan_cache_builds_each_table_once(monkeypatch: pytest.MonkeyPatch) -> None:
    from flexarm_core.control import plan as plan_module

    built: list[object] = []
    real = plan_module.pole_table

    def counted(config: Config) -> object:
        built.append(config)
        return real(config)

    monkeypatch.setattr(plan_module, "pole_table", counted)
    cache = PlanCache()
    first = cache.plan(CONFIG)
    assert cache.plan(apply_overrides(CONFIG, {"plant.tip_mass": 0.05})) is first  # one plan per key and start
    again = cache.plan(apply_overrides(CONFIG, {"controller.omega0_initial": 12.0}))
    assert again is not first and again.pole_table is first.pole_table
    assert cache.table(CONFIG) is first.pole_table
    assert len(built) == 1


def test_apply_overrides_checks_the_design_again_only_where_its_inputs_change(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a cache, a payload change (the loop's command) must not rebuild the discrete design's
    check (1-30 ms in a 2 ms period); a change of what the design depends on is checked in full."""
    from flexarm_core.run import feasibility

    checked: list[tuple[object, ...]] = []
    real = feasibility._design_problem

    def counted(*args: object) -> object:
        checked.append(args)
        return real(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(feasibility, "_design_problem", counted)
    apply_overrides(CONFIG, {"plant.tip_mass": 0.05, "divergence.max_tip_error": 0.7})
    assert checked == []
    apply_overrides(CONFIG, {"controller.outer_pole": 8.0})
    assert len(checked) == 1

"""The product's method has a scenario of its own on the paper's experiment, and it is the defaults.

``flexarm-exp1`` is ``Config()`` (every mechanism on) on Sec. IV's first experiment; the paper's method on
the same arm (``paper-exp1``) is that scenario with the paper's rules, and nothing else."""

from __future__ import annotations

import dataclasses

import pytest

from flexarm_core import Config, apply_overrides, scenario_config, simulate
from flexarm_core.config.scenarios import DEFAULT_SCENARIO, PAPER_MECHANISMS_OFF, PAPER_RULES, SCENARIOS


def test_the_default_scenario_is_the_defaults() -> None:
    assert DEFAULT_SCENARIO == "flexarm-exp1" and DEFAULT_SCENARIO in SCENARIOS
    assert scenario_config(DEFAULT_SCENARIO) == Config()


def test_it_runs_the_paper_experiment_with_the_mechanisms_on() -> None:
    product, paper = scenario_config(DEFAULT_SCENARIO), scenario_config("paper-exp1")
    # the experiment: the same arm, sensors, guess, move and sample time
    assert product.plant == paper.plant and product.sensors == paper.sensors
    assert product.plant.omega0 == pytest.approx(15.2, abs=0.005)  # Sec. IV: true omega0 15.2 rad/s
    assert product.controller.omega0_initial == paper.controller.omega0_initial == 9.0
    move = ("amplitude", "move_time", "start_time", "moves")
    assert [getattr(product.trajectory, k) for k in move] == [getattr(paper.trajectory, k) for k in move]
    assert product.run.sample_time == paper.run.sample_time
    # the paper's method is one --scenario away: the same scenario with the paper's rules
    assert apply_overrides(product, PAPER_RULES) == paper
    # and each mechanism one --set away from it: back at its default, one field differs from the paper's
    changed = [k for k in PAPER_MECHANISMS_OFF if _value(paper, k) != _value(product, k)]
    assert "estimator.acceptance" in changed and "divergence.enabled" in changed
    for key in changed:
        on = apply_overrides(paper, {key: _value(product, key)})
        assert [k for k in PAPER_RULES if _value(on, k) != _value(paper, k)] == [key]


def _value(config: Config, key: str) -> object:
    group, name = key.split(".")
    return getattr(getattr(config, group), name)

def test_its_text_says_what_its_run_does() -> None:
    """"the move starts at once and the estimator identifies on it, the controller retunes provisionally from
    0.12 s into it and at the update as soon as the estimate passes its tests, the rest of the move re-planned
    from the arm's state each time; a 2 s run"."""
    text = SCENARIOS[DEFAULT_SCENARIO].description
    assert "starts at once" in text and "from 0.12 s" in text and "a 2 s run" in text and "paper-exp1" in text
    cfg = scenario_config(DEFAULT_SCENARIO)
    s = simulate(dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, known_shadow_max=0.0)), seed=0).summary
    assert cfg.run.duration == 2.0 and cfg.controller.replan and cfg.controller.provisional_start == 0.12
    assert s["moves"][0]["t_start"] == 0.0  # on its schedule: no hold, no probe
    kinds = [e["type"] for e in s["events"]]
    provisional = [e for e in s["events"] if e["type"] == "omega0_provisional"]
    assert provisional and provisional[0]["t"] == pytest.approx(0.12)  # the first provisional retune at 0.12 s
    # the update during the move, before the paper's Delta = 0.5 s, and the reference re-planned at it
    assert s["t_update"] is not None and 0.12 < s["t_update"] < 0.5 and "omega0_update" in kinds

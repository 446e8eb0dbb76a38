"""The loop process's warm-up: first-call costs paid before the first real period."""

from __future__ import annotations

from flexarm_core.config.params import Config
from flexarm_core.control.plan import RunPlan, plan_change, prepare_run
from flexarm_core.run.configure import apply_overrides
from flexarm_core.run.session import RunSession
from server.rt.watchdog import HoldLimit

#: the warm-up run's mid-run change: a pole change (it retunes both loops and needs another plan)
WARM_UP_CHANGE = {"controller.outer_pole": 11.0}


def warm_up_plans() -> tuple[RunPlan, RunPlan]:
    """The plans of the warm-up run (the defaults) and of its pole change: 0.1-1 s, so the server prepares
    them once (messages.LoopSpec.warm_up_plans) rather than each loop process it starts."""
    config = Config()
    plan = prepare_run(config)
    return plan, plan_change(plan, apply_overrides(config, WARM_UP_CHANGE))


def warm_up(plans: tuple[RunPlan, RunPlan] | None, steps: int = 300) -> None:
    """Step a throwaway run so first-call costs (imports, scipy's set-ups) are not paid in a real period."""
    # the defaults' run on its plans: given by the parent, or prepared here at start-up (before the loop
    # paces: no period pays them); a real run's come with its Start or change (messages.Start.plan)
    plan, changed = plans if plans is not None else warm_up_plans()
    session = RunSession(Config(), seed=0, plan=plan)
    # every command path once: their first calls (scipy's expm set-up and the like) cost
    # 10-20 ms, their later ones 0.2 ms
    actions = {
        steps // 4: session.reidentify,
        steps // 2: lambda: session.update_params(WARM_UP_CHANGE, plan=changed),
        3 * steps // 4: lambda: session.change_payload(0.04),
    }
    for k in range(steps):
        if k in actions:
            actions[k]()
        session.step()
    session.result()
    HoldLimit.for_plant(Config().plant)  # a start computes its run's (scipy's brentq and expm, first call)

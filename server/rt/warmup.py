"""The loop process's warm-up: first-call costs paid before the first real period."""

from __future__ import annotations

from flexarm_core.configure import apply_overrides
from flexarm_core.session import RunSession
from server.rt.watchdog import HoldLimit


def warm_up(steps: int = 300) -> None:
    """Step a throwaway run so first-call costs (imports, caches) are not paid in a real period."""
    from flexarm_core.params import Config

    # without the noise-voltage limit: with it this run would build the outer-pole table here, and this
    # process never builds one (a Start or a change brings it: messages.Start.pole_table)
    session = RunSession(apply_overrides(Config(), {"controller.max_noise_voltage": 0.0}), seed=0)
    # every command path once: their first calls (scipy's expm set-up and the like) cost
    # 10-20 ms, their later ones 0.2 ms
    actions = {
        steps // 4: session.reidentify,
        steps // 2: lambda: session.update_params({"controller.outer_pole": 11.0}),
        3 * steps // 4: lambda: session.change_payload(0.04),
    }
    for k in range(steps):
        if k in actions:
            actions[k]()
        session.step()
    session.result()
    HoldLimit.for_plant(Config().plant)  # a start computes its run's (scipy's brentq and expm, first call)

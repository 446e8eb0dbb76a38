"""``flexarm scenarios``: list the presets."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("scenarios", help="list the scenario presets", description="List the scenario presets.")
    p.add_argument("--json", action="store_true", help="machine-readable, with each preset's overrides")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flexarm_core import SCENARIOS, config_to_flat, scenario_config
    from flexarm_core.config.params import Config

    if args.json:
        defaults = config_to_flat(Config())
        out = []
        for name, sc in SCENARIOS.items():
            flat = config_to_flat(scenario_config(name))
            changed = {k: v for k, v in flat.items() if defaults[k] != v}
            out.append({"name": name, "description": sc.description, "overrides": changed})
        print(json.dumps(out, indent=2))
        return 0
    width = max(len(n) for n in SCENARIOS)
    for name, sc in SCENARIOS.items():
        print(f"{name:<{width}}  {sc.description}")
    return 0

"""``flexarm simulate``: run a scenario offline as fast as the machine allows."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

# The parameter definitions and scenario names only: the run (numpy, scipy) is imported by run().
from flexarm_core.config.overrides import parse_set
from flexarm_core.config.params import PARAM_SPECS
from flexarm_core.config.scenarios import DEFAULT_SCENARIO, SCENARIOS


def _key_value(text: str) -> tuple[str, str]:
    try:
        return parse_set(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    keys = "\n".join(f"  {k:<32} {s.describe_range():<28} {s.doc}" for k, s in PARAM_SPECS.items())
    p = sub.add_parser(
        "simulate",
        help="run a scenario offline, as fast as possible",
        description="Run a scenario on the simulated arm as fast as possible.",
        epilog="parameters for --set (each default and why it is that: docs/parameters.md):\n" + keys,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"one of {', '.join(SCENARIOS)} (default {DEFAULT_SCENARIO}: the product's method on the"
                   " paper's first experiment; paper-exp1: the paper's method on it)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--set", dest="overrides", action="append", type=_key_value, default=[], metavar="KEY=VALUE")
    p.add_argument("--csv", type=Path, help="write one row per sample")
    p.add_argument("--mcap", type=Path, help="write the run as MCAP (Foxglove, PlotJuggler; docs/records.md)")
    p.add_argument("--mat", type=Path, help="write the run as a MATLAB .mat file (docs/records.md)")
    p.add_argument("--plot", type=Path, help="write the paper's figures (4-7) as a PNG")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flexarm_core import ParamError, apply_overrides, scenario_config, simulate
    from flexarm_core.run.record import to_csv
    from server.jsonsafe import json_safe
    from server.textfiles import write_text_atomic

    try:
        config = apply_overrides(scenario_config(args.scenario), dict(args.overrides))
    except KeyError as exc:
        print(f"flexarm simulate: {exc.args[0]}", file=sys.stderr)
        return 2
    except ParamError as exc:
        print(f"flexarm simulate: --set {exc}", file=sys.stderr)
        return 2
    result = simulate(config, seed=args.seed)
    summary = {"scenario": args.scenario, **result.summary}
    if args.csv:
        write_text_atomic(args.csv, to_csv(result.columns))
    if args.mcap:
        from server.records.export_mcap import result_to_mcap

        result_to_mcap(result, args.mcap, scenario=args.scenario, seed=args.seed, start_config=config)
    if args.mat:
        from server.records.export_mat import result_to_mat

        result_to_mat(result, args.mat, scenario=args.scenario, seed=args.seed, start_config=config)
    if args.plot:
        from server.plots import paper_figures  # matplotlib only when asked

        paper_figures(result, args.plot, seed=args.seed)
    if args.json:
        print(json.dumps(json_safe(summary), indent=2))
    else:
        _print_summary(summary)
    return 0


def _print_summary(s: dict[str, Any]) -> None:
    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    sim = s.get("simulation_only") or {}
    moves = s.get("moves") or []
    loss = s.get("loss_of_control")
    rows = {
        "scenario": s.get("scenario"), "omega0_initial": s.get("omega0_initial"),
        "omega0_estimate": s.get("omega0_estimate"), "t_update": s.get("t_update"),
        "omega0_final": s.get("omega0_final"),
        "rms_tip_error_move_1": moves[0]["rms_tip_error"] if moves else None,
        "max_abs_voltage": s.get("max_abs_voltage"), "saturated_fraction": s.get("saturated_fraction"),
        "loss_of_control": f"at {fmt(loss['t'])} s: {loss['reason']}; {loss['response']}" if loss else None,
        "omega0_true_initial (sim)": sim.get("omega0_true_initial"),
        "omega0_true_final (sim)": sim.get("omega0_true_final"),
        "t_within_1pct (sim)": sim.get("t_within_1pct"),
    }  # fmt: skip
    for key, value in rows.items():
        print(f"{key:<28} {fmt(value)}")
    idents = s.get("identifications")
    if isinstance(idents, list) and len(idents) > 1:
        for i in idents[1:]:
            start = f"start {fmt(i['t_start'])} s ({i['reason']})"
            true = (i.get("simulation_only") or {}).get("omega0_true")
            result = f"update {fmt(i['t_update'])} s, omega0 {fmt(i['omega0_estimate'])} (true {fmt(true)})"
            print(f"{'re-identification':<28} {start}, {result}")

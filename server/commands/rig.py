"""``flexarm rig``: run the arm emulator that speaks the hardware-bridge UDP protocol."""

from __future__ import annotations

import argparse
import gc
import signal
import sys
import threading

from server.io.protocol import parse_address


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "rig",
        help="emulate a rig on UDP (the plant in its own process) for `flexarm serve --backend udp`",
        description="Run the simulated arm behind the UDP protocol of docs/hardware-protocol.md.",
    )
    parser.add_argument("--address", default="127.0.0.1:9870",
                        help="host:port to listen on (default 127.0.0.1:9870; port 0 picks one)")
    parser.add_argument("--scenario", default=None, help="take plant and sensors from this scenario")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="parameter override, e.g. plant.tip_mass=0.03 (repeatable)")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    parser.add_argument("--rt-priority", type=int, default=40,
                        help="SCHED_FIFO priority where permitted, like a rig's own controller (0 = off)")
    parser.add_argument("--mute-after", type=int, default=None, metavar="N",
                        help="stop answering after N commands (emulates a pulled cable; for tests)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flexarm_core import Config, ParamError, apply_overrides, scenario_config
    from flexarm_core.config.overrides import parse_sets
    from server.io.rig import RigEmulator
    from server.rt.pacer import request_realtime

    try:
        config = scenario_config(args.scenario) if args.scenario else Config()
        pairs = parse_sets(args.overrides)
        config = apply_overrides(config, pairs)
    except (ParamError, KeyError, ValueError) as exc:
        print(f"flexarm rig: {exc}", file=sys.stderr)
        return 2
    rig = RigEmulator(config, address=parse_address(args.address), seed=args.seed,
                      mute_after=args.mute_after)
    host, port = rig.address
    scheduler = request_realtime(priority=args.rt_priority, cpu=None)
    gc.collect()
    gc.freeze()  # no collector pauses between a command and its reply
    print(f"flexarm rig: listening on {host}:{port} (UDP), sample time {config.run.sample_time:g} s,"
          f" {scheduler}", flush=True)
    # the truth a class's rig question is graded against: flexarm serve --rig-omega0 (docs/classroom.md)
    print(f"flexarm rig: the arm's omega0 is {config.plant.omega0:.4f} rad/s (tip mass {config.plant.tip_mass:g} kg)",
          flush=True)
    signal.signal(signal.SIGTERM, lambda *_: rig.stop())
    worker = threading.Thread(target=rig.serve_forever, name="rig", daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(0.5)
    except KeyboardInterrupt:
        rig.stop()
    rig.close()
    print(f"flexarm rig: stopped after {rig.commands_received} commands", flush=True)
    if rig.after_mute:
        voltage, flags = rig.after_mute[-1]
        print(f"flexarm rig: {len(rig.after_mute)} commands while mute; last voltage {voltage!r} V,"
              f" flags {flags}", flush=True)
    return 0

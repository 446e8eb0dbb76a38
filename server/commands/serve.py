"""``flexarm serve``: the real-time loop, the REST API and (if available) the dashboard."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

GRACEFUL_SHUTDOWN_S = 5  # s: longest wait for open connections after SIGTERM/SIGINT
#: WS /api/stream without permessage-deflate: compressing each message for each stream took 95 %
#: of the event loop's busy time (a 500 Hz stream: about 50 us a message), on the host the
#: real-time loop shares; uncompressed (about 1 kB a message), a 500 Hz stream is 0.5 MB/s, 30 at 50 Hz 1.5 MB/s
WS_PER_MESSAGE_DEFLATE = False


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "serve", help="run the loop and the REST API (default: simulated arm on 127.0.0.1)",
        description="Start the real-time loop in its own process and serve the REST API; "
                    "options also read FLEXARM_<NAME> environment variables.",
    )
    parser.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=None, help="API port (default 8000)")
    parser.add_argument("--data-dir", type=Path, default=None,
                        help="where runs are recorded (default: the user data dir)")
    parser.add_argument("--backend", choices=("sim", "udp"), default=None,
                        help="sim = embedded simulated arm (default), udp = a rig (see `flexarm rig`)")
    parser.add_argument("--rig-address", default=None, help="host:port of the rig (default 127.0.0.1:9870)")
    parser.add_argument("--sample-time", type=float, default=None, dest="sample_time_s",
                        help="control period Ts in s, 0.0005-0.01 (default 0.002)")
    parser.add_argument("--dashboard-port", type=int, default=None,
                        help="dashboard port (default 8080; 0 = no dashboard)")
    parser.add_argument("--foxglove-port", type=int, default=None,
                        help="live Foxglove WebSocket port on the API's host (default 0 = off)")
    parser.add_argument("--seats", type=int, default=None,
                        help="a class of this many sandbox seats (simulated arms), 0-64 (default 0 = none)")
    parser.add_argument("--class-seed", type=int, default=None,
                        help="seed of the seats' hidden tip masses, 0-4294967295 (default 0): same seed, same class")
    parser.add_argument("--rig-slot", type=float, default=None, dest="rig_slot_s",
                        help="share the rig (--rig-address) among the seats by a queue: each slot, 3-3600 s")
    parser.add_argument("--rig-grace", type=float, default=None, dest="rig_grace_s",
                        help="a seat whose page goes away keeps its rig slot or place this long, 2-600 s (default 30)")
    parser.add_argument("--rig-cap", type=float, default=None, dest="rig_cap_s",
                        help="each seat's rig time over the class, 0-36000 s (default 0 = no cap)")
    parser.add_argument("--rig-omega0", type=float, default=None, dest="rig_omega0",
                        help="the rig's reference omega0 for the lab's rig question, rad/s (the emulator's: "
                             "`flexarm rig` prints it)")
    parser.add_argument("--operator-token", default=None, help="needed off loopback; see FLEXARM_OPERATOR_TOKEN")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from server.api.app import create_app
    from server.settings import Settings

    given = {k: v for k, v in vars(args).items()
             if k in Settings.model_fields and v is not None}
    try:
        settings = Settings(**given)
    except ValidationError as exc:
        for error in exc.errors():
            field = ".".join(str(part) for part in error["loc"])
            message = error["msg"].removeprefix("Value error, ")
            print(f"flexarm serve: {field}: {message}" if field else f"flexarm serve: {message}", file=sys.stderr)
        return 2
    app = create_app(settings)
    # SIGTERM and SIGINT: uvicorn stops accepting, then runs the lifespan's shutdown, which
    # stops the loop at a sample boundary (0 V, backend closed) and closes the live run's
    # record with its summary. Open stream clients get this long before they are cut off,
    # so no client can hold the arm's shutdown.
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning",
                            timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
                            ws_per_message_deflate=WS_PER_MESSAGE_DEFLATE)
    server = _announcing_server(config)
    # uvicorn restores these after its shutdown and re-raises the signal that stopped it, so the
    # exit status still says "terminated by a signal" (128 + signal number) to a supervisor
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, _exit_after_shutdown)
    server.run()
    print("flexarm: stopped; loop at 0 V, records closed", flush=True)
    return 0


def announce(app: Any, api_port: int) -> list[str]:
    """The lines printed once the API and the dashboard listen: the ports actually bound, with
    this start's browser secret in the URLs (opening one starts that browser's session)."""
    from server.api.app import dashboard_port, url_host

    settings, policy = app.state.settings, app.state.access
    host = url_host(settings.host)
    dash = dashboard_port(app)
    lines = [f"flexarm: open        {policy.url_with_token(f'http://{host}:{api_port}/')}",
             f"flexarm: API docs    http://{host}:{api_port}/docs  ({_script_access(settings)})",
             "flexarm: dashboard   " + (policy.url_with_token(f"http://{host}:{dash}/") if dash
                                        else "disabled (--dashboard-port 0)" if not settings.dashboard_port
                                        else "not available (see the log)")]
    if dash and settings.dashboard_port and dash != settings.dashboard_port:
        lines.append(f"flexarm: dashboard port {settings.dashboard_port} was taken; it listens on {dash}")
    if settings.foxglove_port:
        bridge = getattr(app.state, "foxglove", None)
        lines.append("flexarm: foxglove    " + (f"ws://{host}:{bridge.port}  (Foxglove or Lichtblick: Open connection, "
                                                 "Foxglove WebSocket)" if bridge is not None
                                                 else "not available (see the log)"))
    if settings.seats:
        lines.append(f"flexarm: class       {settings.seats} seats (class seed {settings.class_seed}): GET "
                     f"http://{host}:{api_port}/api/class with the operator token lists each seat's URL")
    if settings.rig_slot_s is not None:
        lines.append(f"flexarm: rig queue   {settings.rig_address}, slots of {settings.rig_slot_s:g} s, grace "
                     f"{settings.rig_grace_s:g} s: GET http://{host}:{api_port}/api/rig/queue")
    lines.append(f"flexarm: backend {settings.backend}, runs recorded in {settings.data_dir}")
    return lines


def _script_access(settings: Any) -> str:
    """What a script (no browser, no Origin header) needs, as the start-up lines say it."""
    if settings.operator_token is None:
        return "scripts without a browser need no token"
    return ("operator token set: a script's state-changing requests need 'Authorization: Bearer <token>'"
            " (the --operator-token / FLEXARM_OPERATOR_TOKEN value), else 401; reading needs none")


def _announcing_server(config: Any) -> Any:
    """A uvicorn.Server that prints :func:`announce` once its sockets are bound."""
    import uvicorn

    class AnnouncingServer(uvicorn.Server):
        async def startup(self, sockets: Any = None) -> None:
            await super().startup(sockets=sockets)
            if self.should_exit or not self.servers:
                return
            port = self.servers[0].sockets[0].getsockname()[1]
            for line in announce(self.config.app, port):
                print(line, flush=True)

    return AnnouncingServer(config)


def _exit_after_shutdown(signum: int, frame: object) -> None:
    print(f"flexarm: stopped by {signal.Signals(signum).name}; loop at 0 V, records closed", flush=True)
    raise SystemExit(128 + signum)

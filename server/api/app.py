"""The app factory: ``create_app(settings)``; its lifespan starts and stops the lab and pools."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from html import escape
from typing import Any

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.api.abort import ConnectionAbort
from server.api.auth import TokenChecker
from server.api.docs import add_offline_docs
from server.api.errors import method_not_allowed
from server.api.heartbeat import beat_forever
from server.api.limits import BodySizeLimit
from server.api.openapi_doc import install as install_openapi
from server.api.origin import AccessCheck, AccessPolicy, scope_headers, split_host
from server.api.routers import classroom, experiments, health, jobs, params, run, runs, scenarios, state, stream, sweeps
from server.api.routers import rig as rig_routes
from server.api.routers.exports import router as exports_router
from server.api.routers.lab import router as lab_router
from server.api.seat_scope import seats_stay_in_scope
from server.api.stream_hub import StreamCaps, TelemetryHub, stream_caps
from server.api.validation import TextBodyCheck, validation_error
from server.dashboard import start_dashboard_if_available, stop_dashboard
from server.jobs.manager import JobManager
from server.jobs.placement import loop_cpus
from server.lab import LabService
from server.live import start_foxglove_if_enabled, stop_foxglove
from server.seats import Classroom
from server.seats.rig_desk import RigDesk
from server.settings import Settings


def url_host(host: str) -> str:
    """How ``host`` is written in a URL a browser can open: a wildcard bind as 127.0.0.1, an
    IPv6 address in brackets."""
    name = host.strip("[]")
    if name in ("", "0.0.0.0", "::"):
        return "127.0.0.1"
    return f"[{name}]" if ":" in name else name


def _is_operator(request: Request) -> bool:
    """The request carries the operator token (``Authorization: Bearer``) and one is configured."""
    checker: TokenChecker | None = request.app.state.check_token
    scheme, _, credentials = request.headers.get("authorization", "").partition(" ")
    return checker is not None and scheme.lower() == "bearer" and checker(credentials.strip())


def dashboard_port(app: FastAPI) -> int | None:
    """The port the dashboard actually bound (viser moves on to the next free one), or None."""
    handle = getattr(app.state, "dashboard", None)
    port = getattr(handle, "port", None)
    return int(port) if port else None


def access_policy(settings: Settings) -> AccessPolicy:
    token = settings.browser_token.get_secret_value() if settings.browser_token else None
    return AccessPolicy(bind_host=settings.host, allowed_hosts=settings.allowed_hosts,
                        allowed_origins=settings.allowed_origins, session_token=token)


def _seat_hubs(classroom: Classroom | None, settings: Settings) -> dict[str, TelemetryHub]:
    """One telemetry hub per seat: each frame is encoded once per seat, whatever its viewers. A seat's
    streams are capped per credential (its secret is one) and at its share of the summed rate."""
    if classroom is None:
        return {}
    caps = stream_caps(settings)
    mine = StreamCaps(caps.per_credential, caps.per_credential, caps.total_rate_hz / len(classroom.seats))
    return {seat.id: TelemetryHub(seat, mine) for seat in classroom.seats}


def _seat_rig(desk: RigDesk, seat_id: str) -> dict[str, Any]:
    """A seat's place at the rig as its dashboard view shows it; the browser showing it is the seat in contact."""
    desk.queue.seen(seat_id)
    return desk.status(seat_id)


def _rig_desk(settings: Settings, lab: LabService, classroom: Classroom | None) -> RigDesk | None:
    """The class's rig queue and its handovers (``--rig-slot``), started; None without one."""
    if settings.rig_slot_s is None or classroom is None:
        return None
    desk = RigDesk(settings, lab, {seat.id: seat for seat in classroom.seats})
    desk.start()
    return desk


def create_app(settings: Settings | None = None) -> FastAPI:
    """A FastAPI app serving one lab; nothing starts until the lifespan runs.

    ``app.state.access`` is the start's :class:`AccessPolicy` (its ``url_with_token`` gives
    the URLs to print); the dashboard, once started, is ``app.state.dashboard``."""
    settings = settings or Settings()
    policy = access_policy(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        lab = LabService(settings)
        # the class's seats hook into the engine before its loop process starts
        app.state.classroom = Classroom(settings, lab.engine) if settings.seats else None
        await run_in_threadpool(lab.start)
        app.state.lab = lab
        app.state.jobs = JobManager(settings.data_dir, max_running=settings.experiment_workers,
                                    max_live=settings.job_max_live, avoid_cpus=lambda: loop_cpus(lab.engine.pid))
        app.state.rig_desk = _rig_desk(settings, lab, app.state.classroom)  # None without --rig-slot
        desk = app.state.rig_desk
        app.state.dashboard = start_dashboard_if_available(
            lab, settings, policy=policy, classroom=app.state.classroom,
            rig_status=None if desk is None else lambda: desk.status(None),
            seat_rig=None if desk is None else lambda seat_id: _seat_rig(desk, seat_id))
        app.state.foxglove = start_foxglove_if_enabled(lab, settings, policy=policy)  # None unless --foxglove-port
        app.state.telemetry = TelemetryHub(lab, stream_caps(settings))
        app.state.seat_hubs = _seat_hubs(app.state.classroom, settings)
        heartbeat = asyncio.get_running_loop().create_task(beat_forever(lab), name="api-heartbeat")
        try:
            yield
        finally:
            if app.state.rig_desk is not None:
                await run_in_threadpool(app.state.rig_desk.close)
            await app.state.telemetry.close()
            for hub in app.state.seat_hubs.values():
                await hub.close()
            stop_foxglove(app.state.foxglove)
            stop_dashboard(app.state.dashboard)
            await run_in_threadpool(app.state.jobs.close)
            await run_in_threadpool(lab.stop)  # a live run ends as the shutdown's, not as the API's silence
            if app.state.classroom is not None:
                app.state.classroom.close()
            heartbeat.cancel()

    app = FastAPI(
        title="flexarm",
        description="Real-time loop of a single-link flexible arm: algebraic omega0 identification "
                    "and adaptive two-stage GPI control. Units are SI (s, rad, V, N m, kg, rad/s).",
        version="0.1.0",
        lifespan=lifespan,
        docs_url=None, redoc_url=None,  # served from packaged assets: add_offline_docs
        dependencies=[Depends(seats_stay_in_scope)],  # a seat's secret reaches its seat's routes alone
    )
    app.state.access = policy
    app.state.settings = settings
    app.state.dashboard = None
    app.state.foxglove = None
    app.state.classroom = None
    app.state.seat_hubs = {}
    app.state.rig_desk = None
    app.state.check_token = TokenChecker(settings.operator_token) if settings.operator_token else None
    # outermost last: abort, access (before anything reads the body), size, text
    app.add_middleware(TextBodyCheck)
    app.add_middleware(BodySizeLimit)
    app.add_middleware(AccessCheck, policy=policy)
    app.add_middleware(ConnectionAbort)  # outermost: sees the server's own send
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_exception_handler(StarletteHTTPException, method_not_allowed)  # Allow: every method at the path
    for module in (health, state, params, scenarios, run, runs, experiments, sweeps, jobs, stream):
        app.include_router(module.router)
    app.include_router(exports_router)  # GET /api/runs/{id}/data.mcap, data.mat
    app.include_router(classroom.router)  # /api/class: the instructor's
    app.include_router(classroom.page)  # /seat/{id}: a seat's URL
    app.include_router(lab_router)  # /api/lab: the lab's questions and a seat's answers
    app.include_router(rig_routes.router)  # /api/rig: the class's rig queue
    add_offline_docs(app)
    install_openapi(app, settings)  # security, status codes and the parameter schema as they are

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def root(request: Request) -> str:
        port = dashboard_port(request.app)
        dash_link = ""
        if port:
            host = split_host(request.headers.get("host", ""))[0] or settings.host
            dash = f"http://{url_host(host)}:{port}/"
            # only a browser in this start's session (or the operator) gets the dashboard's secret with
            # the link; without the secret the link would only lead to the dashboard's 403 page
            if policy.has_session(scope_headers(request.scope)) or _is_operator(request):
                href = policy.url_with_token(dash)
                dash_link = f'<li><a href="{escape(href)}">Dashboard</a> ({escape(dash)})</li>'
            else:
                dash_link = (f"<li>Dashboard at {escape(dash)}: open the URL <code>flexarm serve</code> printed "
                             f"(<code>flexarm: dashboard   {escape(dash)}?token=...</code>); opened through its "
                             "printed <code>flexarm: open</code> URL, this page links it</li>")
        return (
            "<!doctype html><title>flexarm</title><h1>flexarm</h1><ul>"
            '<li><a href="/docs">API docs (OpenAPI)</a></li>'
            f'{dash_link}<li><a href="/api/state">current state</a></li>'
            '<li><a href="/api/runs">recorded runs</a></li></ul>'
        )

    return app

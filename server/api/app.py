"""The app factory: ``create_app(settings)``; its lifespan starts and stops the lab and pools."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse
from starlette.concurrency import run_in_threadpool

from server.api.abort import ConnectionAbort
from server.api.auth import TokenChecker
from server.api.limits import BodySizeLimit
from server.api.routers import experiments, health, params, run, runs, scenarios, state, stream, sweeps
from server.api.routers.exports import router as exports_router
from server.api.validation import validation_error
from server.dashboard import start_dashboard_if_available, stop_dashboard
from server.experiments import make_pool
from server.lab import Lab
from server.settings import Settings


def dashboard_url(settings: Settings) -> str | None:
    return f"http://{settings.host}:{settings.dashboard_port}/" if settings.dashboard_port else None


def create_app(settings: Settings | None = None) -> FastAPI:
    """A FastAPI app serving one lab; nothing starts until the lifespan runs."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        lab = Lab(settings)
        await run_in_threadpool(lab.start)
        app.state.lab = lab
        app.state.experiment_pool = make_pool(settings.experiment_workers)
        app.state.dashboard = start_dashboard_if_available(lab, settings)
        try:
            yield
        finally:
            stop_dashboard(app.state.dashboard)
            app.state.experiment_pool.shutdown(wait=False, cancel_futures=True)
            await run_in_threadpool(lab.stop)

    app = FastAPI(
        title="flexarm",
        description="Real-time loop of a single-link flexible arm: algebraic omega0 identification "
                    "and adaptive two-stage GPI control. Units are SI (s, rad, V, N m, kg, rad/s).",
        version="0.1.0",
        lifespan=lifespan,
    )
    app.state.check_token = TokenChecker(settings.operator_token) if settings.operator_token else None
    app.add_middleware(BodySizeLimit)
    app.add_middleware(ConnectionAbort)  # outermost: sees the server's own send
    app.add_exception_handler(RequestValidationError, validation_error)
    for module in (health, state, params, scenarios, run, runs, experiments, sweeps, stream):
        app.include_router(module.router)
    app.include_router(exports_router)  # GET /api/runs/{id}/data.mcap, data.mat

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def root() -> str:
        dash = dashboard_url(settings)
        dash_link = f'<li><a href="{dash}">Dashboard</a> ({dash})</li>' if dash else ""
        return (
            "<!doctype html><title>flexarm</title><h1>flexarm</h1><ul>"
            '<li><a href="/docs">API docs (OpenAPI)</a></li>'
            f'{dash_link}<li><a href="/api/state">current state</a></li>'
            '<li><a href="/api/runs">recorded runs</a></li></ul>'
        )

    return app

"""HTTP API under ``/api`` (OpenAPI at ``/docs``) and the WebSocket telemetry.

``create_app(runtime)`` is the app factory.  The :class:`~console.live.runtime.Runtime`
is injected into every endpoint with ``Depends(get_runtime)``, so tests can swap
it through ``app.dependency_overrides``.  With ``runtime_factory`` instead of a
runtime the app owns it: created on startup and closed on shutdown (``lifespan``).

Threading: endpoints that talk to the engine are plain ``def`` (FastAPI runs them
in its thread pool: the command pipe blocks for about one tick); the
WebSocket handler is ``async`` and only reads the in-memory history.

Validation: the request models are built from the same ``param(...)`` metadata
as the backend's dataclasses, so the ranges in ``/docs``, in the sliders and in
the 422 answers have one source.  A 422 names the field and its allowed range::

    {"detail": [{"loc": ["body", "alpha"], "type": "param_range",
                 "msg": "Gains.alpha = 0.5 is not allowed: must be a finite number in (1, 1000]",
                 "ctx": {"field": "Gains.alpha", "allowed": "a finite number in (1, 1000]"}}]}
"""

from __future__ import annotations

import asyncio
import time
from contextlib import asynccontextmanager
from typing import Callable

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from backend.params import ParameterError
from backend.telemetry import CommandError
from console import security as _security
from console.live.events import EngineUnavailable
from console.live.runtime import Conflict, Runtime
from console.web._allow import install_allow_header
from console.web._openapi import document_responses
from console.web.docs import install_docs
from console.web.models import GainsUpdate, SimUpdate, model_from_params
from console.web.routers import (
    _param_error,
    gains_router,
    get_runtime,
    recordings_router,
    safety_router,
    status_router,
    trials_router,
)
from console.web.telemetry_ws import (
    JOINT_KEYS,
    SAMPLE_KEYS,
    sample_json,
    telemetry_router,
)

__all__ = ["create_app", "get_runtime", "model_from_params", "GainsUpdate", "SimUpdate", "ApiServerThread", "sample_json", "SAMPLE_KEYS", "JOINT_KEYS"]

# -- factory -----------------------------------------------------------------------------
def _notifier(rt: Runtime):
    """Control changes (console.security) go into the runtime's event log and recording."""
    return lambda kind, text, data: rt.notify(kind, "console", text, **data)


def create_app(
    runtime: Runtime | None = None,
    *,
    runtime_factory: Callable[[], Runtime] | None = None,
    security: "_security.Security | None" = None,
) -> FastAPI:
    """The console's FastAPI app.

    Args:
        runtime: a started runtime the caller owns (the app does not close it).
        runtime_factory: builds and starts a runtime at startup; the app closes it at shutdown.
        security: tokens, allowlists and control lease (console.security), shared with the view;
            default: new random tokens and no allowed port yet (:class:`ApiServerThread` adds its own),
            i.e. closed until configured.
    """
    sec = security if security is not None else _security.Security.create()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        owned = None
        if getattr(app.state, "runtime", None) is None and runtime_factory is not None:
            owned = await asyncio.to_thread(runtime_factory)
            app.state.runtime = owned
            sec.bind_events(_notifier(owned))
        try:
            yield
        finally:
            if owned is not None:
                await asyncio.to_thread(owned.close)
                app.state.runtime = None

    app = FastAPI(
        title="mipexo operator console",
        version="0.1.0",
        summary="Live exoskeleton engine (MIP / SAC): status, gains, trials, e-stop, recordings, telemetry.",
        lifespan=lifespan,
        docs_url=None,  # served from local assets below (no CDN)
        redoc_url=None,
    )
    install_docs(app)
    install_allow_header(app)
    document_responses(app)
    app.state.runtime = runtime
    if runtime is not None:
        sec.bind_events(_notifier(runtime))
    _security.install(app, sec)

    @app.exception_handler(ParameterError)
    async def _on_param_error(request: Request, exc: ParameterError):
        return _param_error(exc)

    @app.exception_handler(CommandError)
    async def _on_engine_gone(request: Request, exc: CommandError):
        return JSONResponse(status_code=503, content={"detail": f"engine: {exc}"})

    @app.exception_handler(EngineUnavailable)
    async def _on_engine_unavailable(request: Request, exc: EngineUnavailable):
        return JSONResponse(status_code=503, content={"detail": str(exc)})

    @app.exception_handler(Conflict)
    async def _on_conflict(request: Request, exc: Conflict):
        return JSONResponse(status_code=409, content={"detail": str(exc)})

    for r in (status_router, gains_router, trials_router, safety_router, recordings_router, telemetry_router):
        app.include_router(r, prefix="/api")
    from ..catalog import routers as catalog_routers  # /api/subjects, /api/sessions, /api/trials, /api/presets, /trials (app.state.catalog)

    for r in catalog_routers():
        app.include_router(r)

    @app.get("/", include_in_schema=False)
    def root() -> dict:
        return {"api": "/api/status", "docs": "/docs", "telemetry": "/api/telemetry", "trials": "/trials"}

    return app


class ApiServerThread:
    """uvicorn serving ``app`` in a background thread (tests, ``mipexo bench --live``).

    ``mipexo serve`` runs uvicorn on the main thread instead (signals, Ctrl-C).
    """

    def __init__(self, app: FastAPI, *, host: str = "127.0.0.1", port: int = 8000) -> None:
        import threading

        import uvicorn

        self.host, self.port = host, port
        sec = app.state.security
        sec.add_port(port)
        tls = {"ssl_certfile": sec.tls_cert, "ssl_keyfile": sec.tls_key} if sec.tls_cert else {}
        self.scheme = sec.scheme
        self.server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="on", **tls))
        self.thread = threading.Thread(target=self.server.run, name="mipexo-api", daemon=True)

    def start(self, timeout: float = 10.0) -> "ApiServerThread":
        self.thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError(f"API server did not start on {self.host}:{self.port}")
            time.sleep(0.02)
        return self

    @property
    def url(self) -> str:
        return f"{self.scheme}://{self.host}:{self.port}"

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(5.0)

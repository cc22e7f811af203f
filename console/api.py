"""HTTP API under ``/api`` (OpenAPI at ``/docs``) and the WebSocket telemetry.

``create_app(runtime)`` is the app factory.  The :class:`~console.runtime.Runtime`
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
import json
import math
import time
from contextlib import asynccontextmanager
from typing import Annotated, Any, Callable, Literal, Optional

import numpy as np
from fastapi import APIRouter, Depends, FastAPI, HTTPException, Query, Request, WebSocket, WebSocketDisconnect, status
from fastapi.encoders import jsonable_encoder
from fastapi.responses import FileResponse, JSONResponse
from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator
from pydantic_core import PydanticCustomError
from starlette.requests import HTTPConnection

from backend.gains import Gains
from backend.params import ParameterError, allowed_text, check_value, spec
from backend.telemetry import GAIT_COLUMNS, JOINT_COLUMNS, CommandError

from . import security as _security
from .runtime import Conflict, Event, Runtime, SimKnobs

__all__ = ["create_app", "get_runtime", "model_from_params", "GainsUpdate", "SimUpdate"]


# -- models from the parameter metadata ---------------------------------------------
def _schema_extra(md: dict) -> dict:
    extra: dict[str, Any] = {}
    if md.get("lo") is not None:
        extra["exclusiveMinimum" if md.get("lo_open") else "minimum"] = md["lo"]
    if md.get("hi") is not None:
        extra["exclusiveMaximum" if md.get("hi_open") else "maximum"] = md["hi"]
    if md.get("unit"):
        extra["x-unit"] = md["unit"]
    return extra


def model_from_params(cls, name: str, *, live_only: bool = True) -> type[BaseModel]:
    """A pydantic model whose optional fields are ``cls``'s parameters (partial update).

    Each value is checked with the backend's own ``check_value``; a violation is
    a ``param_range`` error naming the field and the allowed range.
    """
    owner = cls.__name__
    fields: dict[str, Any] = {}
    metas: dict[str, dict] = {}
    for n, md in spec(cls):
        if live_only and not md.get("live"):
            continue
        metas[n] = md
        doc = md.get("doc", "") + (f" [{md['unit']}]" if md.get("unit") else "") + f"; {allowed_text(md)}"
        fields[n] = (Optional[float], Field(None, description=doc, json_schema_extra=_schema_extra(md)))

    def _check(v, info):
        if v is None:
            return v
        md = metas[info.field_name]
        try:
            return check_value(owner, info.field_name, md, v)
        except ParameterError as exc:
            raise PydanticCustomError(
                "param_range",
                "{field} = {value} is not allowed: must be {allowed}",
                {"field": exc.field, "value": exc.value, "allowed": exc.allowed},
            ) from None

    validators = {"check_range": field_validator(*metas, mode="before")(_check)}
    return create_model(name, __config__=ConfigDict(extra="forbid"), __validators__=validators, **fields)


GainsUpdate = model_from_params(Gains, "GainsUpdate")


def _sim_model():
    return model_from_params(SimKnobs, "SimUpdate")


SimUpdate = _sim_model()


class TrialStart(BaseModel):
    """Start a trial.  Omitted fields keep the console's current choice."""

    model_config = ConfigDict(extra="forbid")
    controller: Optional[Literal["mip", "sac"]] = Field(None, description="MIP or SAC")
    plant: Optional[str] = Field(None, description="plant registry name; must be the console's plant (e.g. 'sim')")
    pilot: Optional[Literal["sine", "multi", "gait"]] = Field(None, description="pilot trajectory (simulated plant): sine or multi for the 1-DOF leg, gait (the default) for the two-link leg")
    predictor: Optional[Literal["ilc", "paper"]] = Field(None, description="interaction predictor")
    leg: Optional[Literal["1dof", "two-link"]] = Field(None, description="which leg (default: the console's, `mipexo serve --leg`)")
    speed: Optional[float] = Field(None, description="two-link leg: walking speed of the gait pilot [m/s] (sets the simulation knob `speed`); " + allowed_text(dict(spec(SimKnobs))["speed"]), json_schema_extra=_schema_extra(dict(spec(SimKnobs))["speed"]))

    @field_validator("speed", mode="before")
    @classmethod
    def _check_speed(cls, v):
        if v is None:
            return v
        try:
            return check_value("SimKnobs", "speed", dict(spec(SimKnobs))["speed"], v)
        except ParameterError as exc:
            raise PydanticCustomError(
                "param_range", "{field} = {value} is not allowed: must be {allowed}", {"field": exc.field, "value": exc.value, "allowed": exc.allowed}
            ) from None


class ControllerSet(BaseModel):
    model_config = ConfigDict(extra="forbid")
    controller: Literal["mip", "sac"]


class RecordSet(BaseModel):
    model_config = ConfigDict(extra="forbid")
    on: bool


class MarkIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    note: str = Field("mark", max_length=500)


class EstopIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: str = Field("", max_length=200)


# -- dependency -------------------------------------------------------------------------
def get_runtime(conn: HTTPConnection) -> Runtime:
    """The app's runtime (override in tests with ``app.dependency_overrides[get_runtime]``)."""
    rt = getattr(conn.app.state, "runtime", None)
    if rt is None:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, "runtime not started")
    return rt


RT = Annotated[Runtime, Depends(get_runtime)]


def _param_error(exc: ParameterError) -> JSONResponse:
    name = exc.field.split(".")[-1]
    return JSONResponse(
        status_code=422,
        content=jsonable_encoder(
            {
                "detail": [
                    {
                        "loc": ["body", name],
                        "type": "param_range",
                        "msg": str(exc),
                        "ctx": {"field": exc.field, "value": exc.value, "allowed": exc.allowed},
                    }
                ]
            }
        ),
    )


def _clean(obj):
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


# -- routers ------------------------------------------------------------------------------
status_router = APIRouter(tags=["status"])
gains_router = APIRouter(tags=["gains"])
trials_router = APIRouter(tags=["trials"])
safety_router = APIRouter(tags=["safety"])
recordings_router = APIRouter(tags=["recordings"])
telemetry_router = APIRouter(tags=["telemetry"])


@status_router.get("/status", summary="Engine, loop timing, fault, trial and recording state")
def get_status(rt: RT, request: Request) -> dict:
    return _clean({**rt.status(), "control": request.app.state.security.lease.status()})


@status_router.get("/events", summary="Recent events (gain changes, marks, faults, trials)")
def get_events(rt: RT, since: float = Query(0.0, description="only events after this wall-clock time (s)")) -> list[dict]:
    return _clean([e.to_dict() for e in list(rt.events) if e.time > since])


@status_router.post("/marks", status_code=201, summary="Put a note into the recording")
def post_mark(rt: RT, body: MarkIn) -> dict:
    return _clean(rt.mark(body.note, source="api").to_dict())


@gains_router.get("/gains", summary="Current gains")
def get_gains(rt: RT) -> dict:
    return rt.gains.current.to_dict()


@gains_router.put("/gains", summary="Change some gains (the engine slews to them)")
def put_gains(rt: RT, body: GainsUpdate) -> dict:  # type: ignore[valid-type]
    changes = body.model_dump(exclude_none=True)
    if changes:
        rt.gains.update("api", **changes)
    return rt.gains.current.to_dict()


@gains_router.get("/sim", summary="Simulation knobs (coupling, model error, pilot)")
def get_sim(rt: RT) -> dict:
    return rt.sim.current.to_dict()


@gains_router.put("/sim", summary="Change simulation knobs (simulated plant only)")
def put_sim(rt: RT, body: SimUpdate) -> dict:  # type: ignore[valid-type]
    if rt.plant != "sim":
        raise HTTPException(409, f"simulation parameters need the simulated plant (this console drives {rt.plant!r})")
    changes = body.model_dump(exclude_none=True)
    if changes:
        rt.sim.update("api", **changes)
    return rt.sim.current.to_dict()


@gains_router.get("/gains/schema", summary="Allowed ranges of gains and simulation knobs")
def get_gain_schema() -> dict:
    SimLive = SimKnobs

    def one(cls):
        return {n: {k: md.get(k) for k in ("lo", "hi", "lo_open", "hi_open", "unit", "doc", "default")} for n, md in spec(cls) if md.get("live")}

    return {"gains": one(Gains), "sim": one(SimLive)}


@trials_router.post("/trials", status_code=201, summary="Start a trial (controller, plant, pilot, leg, walking speed)")
def post_trial(rt: RT, body: TrialStart) -> dict:
    try:
        return _clean(rt.start_trial(**body.model_dump(exclude_none=True), source="api"))
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None


@trials_router.get("/trials/current", summary="The running trial")
def get_current_trial(rt: RT) -> dict:
    t = rt.trial
    if t is None:
        raise HTTPException(404, "no trial is running")
    return _clean(t)


@trials_router.post("/trials/current/stop", summary="Stop the running trial and close its recording")
def stop_trial(rt: RT) -> dict:
    try:
        return _clean(rt.stop_trial(source="api"))
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None


@trials_router.put("/controller", summary="Switch MIP <-> SAC (also during a trial, without a torque jump)")
def put_controller(rt: RT, body: ControllerSet) -> dict:
    rt.set_controller(body.controller, source="api")
    return {"controller": rt.controller}


@trials_router.put("/record", summary="Record trials on/off")
def put_record(rt: RT, body: RecordSet) -> dict:
    rt.set_record(body.on, source="api")
    return {"record": rt.record}


@safety_router.post("/estop", summary="E-stop: zero torque, latched until reset")
def post_estop(rt: RT, body: Optional[EstopIn] = None) -> dict:
    return rt.estop(source="api", reason=body.reason if body else "")


@safety_router.post("/estop/reset", summary="Clear the fault latch (not while a trial runs)")
def post_estop_reset(rt: RT) -> dict:
    try:
        return rt.reset_fault(source="api")
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None


@recordings_router.get("/recordings", summary="Trial recordings (.rrd)")
def list_recordings(rt: RT) -> list[dict]:
    return rt.list_recordings()


@recordings_router.get(
    "/recordings/{rec_id}",
    summary="Download one recording",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}}, 404: {"description": "no such recording"}},
)
def get_recording(rt: RT, rec_id: str):
    try:
        path = rt.recording_path(rec_id)
    except KeyError:
        raise HTTPException(404, f"no recording {rec_id!r}") from None
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)


SAMPLE_KEYS = ("tick", "mono", "t", "theta_h", "theta", "theta_hat", "tau_h", "tau_hat_h", "tau_c", "tau_cmd", "phi", "authority", "fault", "mode", "trial", "gain_seq")
JOINT_KEYS = ("n_joints", *JOINT_COLUMNS, *GAIT_COLUMNS)
"""Extra keys of a two-link sample (``n_joints`` = 2): ``theta_h_hip`` ... ``authority_knee``, ``gait_phase``, ``stance``, ``speed``.
In a two-link sample the 1-DOF keys carry the hip."""


def sample_json(rec) -> dict:
    out = {}
    keys = SAMPLE_KEYS + JOINT_KEYS if int(rec["n_joints"]) == 2 else SAMPLE_KEYS
    for k in keys:
        v = rec[k].item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


@telemetry_router.websocket("/telemetry")
async def telemetry(ws: WebSocket, rate: float = 50.0):
    """Decimated samples as JSON (``{"type": "sample", ...}``) at ``rate`` Hz (1-200), and events (``{"type": "event", ...}``).

    ``mono`` is the engine's CLOCK_MONOTONIC at the tick, ``sent`` the console's
    at sending: on the same host ``time.monotonic() - mono`` on arrival is the
    engine -> WebSocket latency.
    """
    rt: Runtime = get_runtime(ws)
    await ws.accept()
    rate = min(200.0, max(1.0, float(rate)))
    period = 1.0 / rate
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue = asyncio.Queue(maxsize=200)

    def on_event(ev: Event) -> None:
        def put() -> None:
            if not queue.full():
                queue.put_nowait(ev)

        loop.call_soon_threadsafe(put)

    rt.subscribe(on_event)
    last_n = 0
    try:
        await ws.send_text(json.dumps({"type": "hello", "rate": rate, "fields": list(SAMPLE_KEYS), "joint_fields": list(JOINT_KEYS)}))
        next_t = loop.time()
        while True:
            while not queue.empty():
                ev = queue.get_nowait()
                await ws.send_text(json.dumps(_clean({"type": "event", **ev.to_dict()})))
            n = rt.history.n
            if n != last_n:
                last = rt.history.last(1)
                last_n = n
                if len(last):
                    rec = last[0]
                    msg = sample_json(rec)
                    msg["type"] = "sample"
                    msg["sent"] = time.monotonic()
                    await ws.send_text(json.dumps(msg))
            next_t += period
            delay = next_t - loop.time()
            if delay < -period:  # fell behind: do not burst
                next_t = loop.time()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))
    except (WebSocketDisconnect, RuntimeError, ConnectionError):
        pass
    finally:
        rt.unsubscribe(on_event)


# -- factory -----------------------------------------------------------------------------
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
            sec.bind_events(owned.emit_event)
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
    )
    app.state.runtime = runtime
    if runtime is not None:
        sec.bind_events(runtime.emit_event)
    _security.install(app, sec)

    @app.exception_handler(ParameterError)
    async def _on_param_error(request: Request, exc: ParameterError):
        return _param_error(exc)

    @app.exception_handler(CommandError)
    async def _on_engine_gone(request: Request, exc: CommandError):
        return JSONResponse(status_code=503, content={"detail": f"engine: {exc}"})

    @app.exception_handler(Conflict)
    async def _on_conflict(request: Request, exc: Conflict):
        return JSONResponse(status_code=409, content={"detail": str(exc)})

    for r in (status_router, gains_router, trials_router, safety_router, recordings_router, telemetry_router):
        app.include_router(r, prefix="/api")

    @app.get("/", include_in_schema=False)
    def root() -> dict:
        return {"api": "/api/status", "docs": "/docs", "telemetry": "/api/telemetry"}

    return app


class ApiServerThread:
    """uvicorn serving ``app`` in a background thread (tests, ``mipexo bench --live``).

    ``mipexo serve`` runs uvicorn on the main thread instead (signals, Ctrl-C).
    """

    def __init__(self, app: FastAPI, *, host: str = "127.0.0.1", port: int = 8000) -> None:
        import threading

        import uvicorn

        self.host, self.port = host, port
        app.state.security.add_port(port)
        self.server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="on"))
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
        return f"http://{self.host}:{self.port}"

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(5.0)

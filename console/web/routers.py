"""The API's REST routers, one per resource (status, gains, trials, safety, recordings), and the runtime dependency."""

from __future__ import annotations

import math
from typing import Annotated, Optional

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Query, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.responses import FileResponse, JSONResponse
from starlette.requests import HTTPConnection

from backend.gains import Gains
from backend.params import ParameterError, spec
from console.live.runtime import Conflict, Runtime, SimKnobs
from console.web.models import (
    ControllerSet,
    EstopIn,
    GainsUpdate,
    MarkIn,
    RecordSet,
    SimUpdate,
    TrialStart,
)

__all__ = ["get_runtime", "status_router", "gains_router", "trials_router", "safety_router", "recordings_router"]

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


@status_router.get("/status", summary="Engine, loop timing, fault, trial and recording state; tau_cmd: the newest commanded torque [N·m]; control: who holds it")
def get_status(rt: RT, request: Request) -> dict:
    last = rt.history.last(1)
    tau_cmd = float(last["tau_cmd"][0]) if len(last) else None
    return _clean({**rt.status(), "tau_cmd": tau_cmd, "control": request.app.state.security.lease.status()})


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
    rt.require_engine()  # 503 while the engine is gone: never a 200 that applies nothing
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
    rt.require_engine()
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
    leg = body.leg or rt.leg
    if body.leg is None and body.pilot is not None and (body.pilot == "gait") != (leg == "two-link"):
        raise HTTPException(409, f"pilot {body.pilot!r} does not fit this console's {leg} leg: give leg too ('gait' walks the two-link leg, 'sine' and 'multi' drive the 1dof leg)")
    if leg == "two-link" and rt.plant != "sim":
        raise HTTPException(409, f"the two-link leg is simulated only; this console drives {rt.plant!r}")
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
    rt.require_engine()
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


@safety_router.post("/engine/restart", summary="A fresh engine process in the safe idle state, after engine_lost (409 while the engine runs)")
def post_engine_restart(rt: RT) -> dict:
    return rt.restart_engine(source="api")  # Conflict -> 409 (the app's handler)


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

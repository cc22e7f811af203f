"""REST routes of the catalogue: ``/api/catalog``, ``/api/subjects``, ``/api/sessions``, ``/api/trials`` (history), ``/api/presets``.

The routes use the app's :class:`~console.catalog.CatalogLink` (``app.state.catalog``,
set by :func:`console.catalog.attach`); without one, or with a catalogue that
could not be opened, they answer 503 with the reason.  Endpoints are plain
``def`` (FastAPI's thread pool): the catalogue and the .rrd reads block.
Presets are checked with the gains' own ranges (the 422 names the gain and its range).
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional

import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi import Path as FastApiPath
from fastapi.responses import FileResponse
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StrictBool, field_validator
from starlette.requests import HTTPConnection

from backend.gains import Gains

from ..web.models import model_from_params
from ..web.routers import _clean
from ._store import SUBJECT_FIELDS, TRIAL_SORT_KEYS, CatalogError

__all__ = ["router", "get_link"]

router = APIRouter(
    prefix="/api",
    # every route looks something up by reference (a subject, session, trial, preset or file): _guard's 404
    responses={404: {"description": "no such subject, session, trial, preset or file"}},
)

PresetGains = model_from_params(Gains, "PresetGains")


def get_link(conn: HTTPConnection):
    """The app's catalogue link; 503 when the console has none or it is unusable."""
    link = getattr(conn.app.state, "catalog", None)
    if link is None:
        raise HTTPException(503, "this console has no trial catalogue (mipexo serve --catalog PATH)")
    if link.catalog is None:
        raise HTTPException(503, f"trial catalogue unavailable: {link.error}")
    return link


Link = Annotated[object, Depends(get_link)]


def _cat(link):
    return link.catalog


def _guard(fn):
    try:
        return _clean(fn())
    except KeyError as exc:
        raise HTTPException(404, str(exc.args[0] if exc.args else exc)) from None
    except CatalogError as exc:
        raise HTTPException(503, str(exc)) from None


def _no_bool(v):
    """JSON's true is no id (lax int would take it as 1; 4450.0 stays an integer, as JSON Schema says)."""
    if isinstance(v, bool):
        raise ValueError("must be an integer, not a boolean")
    return v


def _iso_date(v: str) -> str:
    try:
        ok = len(v) == 10 and datetime.date.fromisoformat(v).isoformat() == v
    except ValueError:
        ok = False
    if not ok:
        raise ValueError("must be a calendar date YYYY-MM-DD")
    return v


ROW_ID_MAX = 2**53 - 1
RowId = Annotated[int, FastApiPath(ge=1, le=ROW_ID_MAX, description="row id")]
"""A catalogue row id: an integer that JSON and SQLite both hold exactly (a larger one is a 422, not an overflow)."""

IsoDate = Annotated[str, Field(json_schema_extra={"format": "date"}), AfterValidator(_iso_date)]
"""A calendar date as ``YYYY-MM-DD`` (the schema says ``format: date``; "0" or 2023-02-30 is a 422)."""


# -- models ---------------------------------------------------------------------------
class SubjectIn(BaseModel):
    """A subject: a lab code and, where known, body mass and segment lengths (no other personal data)."""

    model_config = ConfigDict(extra="forbid")
    code: str = Field(..., min_length=1, max_length=64, pattern=r"\S", description="lab code, e.g. S07 (not only blanks)")
    name: Optional[str] = Field(None, max_length=128, description="optional; leave empty for pseudonymous studies")
    notes: str = Field("", max_length=2000)
    mass_kg: Optional[float] = Field(None, strict=True, ge=SUBJECT_FIELDS["mass_kg"][0], lt=SUBJECT_FIELDS["mass_kg"][1], description="body mass [kg], 1-400")
    height_m: Optional[float] = Field(None, strict=True, ge=SUBJECT_FIELDS["height_m"][0], lt=SUBJECT_FIELDS["height_m"][1], description="body height [m], 0.3-2.6")
    thigh_m: Optional[float] = Field(None, strict=True, ge=SUBJECT_FIELDS["thigh_m"][0], lt=SUBJECT_FIELDS["thigh_m"][1], description="thigh length [m], 0.05-1")
    shank_m: Optional[float] = Field(None, strict=True, ge=SUBJECT_FIELDS["shank_m"][0], lt=SUBJECT_FIELDS["shank_m"][1], description="shank length [m], 0.05-1")


class SubjectPatch(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Optional[str] = Field(None, max_length=128)
    notes: Optional[str] = Field(None, max_length=2000)
    mass_kg: Optional[float] = Field(None, strict=True, ge=SUBJECT_FIELDS["mass_kg"][0], lt=SUBJECT_FIELDS["mass_kg"][1])
    height_m: Optional[float] = Field(None, strict=True, ge=SUBJECT_FIELDS["height_m"][0], lt=SUBJECT_FIELDS["height_m"][1])
    thigh_m: Optional[float] = Field(None, strict=True, ge=SUBJECT_FIELDS["thigh_m"][0], lt=SUBJECT_FIELDS["thigh_m"][1])
    shank_m: Optional[float] = Field(None, strict=True, ge=SUBJECT_FIELDS["shank_m"][0], lt=SUBJECT_FIELDS["shank_m"][1])


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    subject: Optional[str] = Field(None, description="subject id or code")
    operator: str = Field("", max_length=128)
    notes: str = Field("", max_length=2000)
    date: Optional[IsoDate] = Field(None, description="YYYY-MM-DD (default today)")
    activate: StrictBool = Field(True, description="file this console's next trials under the new session")


class SessionPatch(BaseModel):
    model_config = ConfigDict(extra="forbid")
    notes: Optional[str] = Field(None, max_length=2000)
    operator: Optional[str] = Field(None, max_length=128)
    closed: Optional[StrictBool] = None


class ActiveSession(BaseModel):
    model_config = ConfigDict(extra="forbid")
    session: Optional[int] = Field(None, ge=1, le=ROW_ID_MAX, description="session id, or null: trials filed under no session")

    _session_not_bool = field_validator("session", mode="before")(staticmethod(_no_bool))


class NotesIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    notes: str = Field(..., max_length=5000)


class PresetIn(BaseModel):
    """Save a preset: the console's current gains, with ``gains`` (if given) applied over them."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., min_length=1, max_length=64)
    subject: Optional[str] = Field(None, description="subject id or code (default: the active session's subject; 'lab' for a lab-wide preset)")
    gains: Optional[PresetGains] = None  # type: ignore[valid-type]


# -- catalogue, subjects, sessions ---------------------------------------------------------
@router.get("/catalog", tags=["catalog"], summary="Catalogue file, schema version, active session, errors")
def get_catalog(conn: HTTPConnection) -> dict:
    link = getattr(conn.app.state, "catalog", None)
    if link is None:
        return {"ok": False, "error": "this console has no trial catalogue"}
    return _clean({**link.status(), **({"info": link.catalog.info()} if link.catalog is not None else {})})


@router.get("/subjects", tags=["subjects"], summary="Subjects (with their trial counts)")
def list_subjects(link: Link) -> list[dict]:
    return _guard(lambda: _cat(link).subjects())


@router.post("/subjects", tags=["subjects"], status_code=201, summary="Add a subject", responses={409: {"description": "another subject has this code"}})
def post_subject(link: Link, body: SubjectIn) -> dict:
    d = body.model_dump()
    code = d.pop("code").strip()
    try:
        _cat(link).subject(code)
    except KeyError:
        pass
    else:  # a state conflict, not a bad value
        raise HTTPException(409, f"subject code {code!r} is taken: pick another (or PATCH /api/subjects/{code})")
    return _guard(lambda: _cat(link).add_subject(code, name=d.pop("name"), notes=d.pop("notes"), **d))


@router.get("/subjects/{ref}", tags=["subjects"], summary="One subject, by id or code")
def get_subject(link: Link, ref: str) -> dict:
    return _guard(lambda: _cat(link).subject(ref))


@router.patch("/subjects/{ref}", tags=["subjects"], summary="Change a subject's name, notes or measures")
def patch_subject(link: Link, ref: str, body: SubjectPatch) -> dict:
    return _guard(lambda: _cat(link).update_subject(ref, **body.model_dump(exclude_none=True)))


@router.get("/sessions", tags=["sessions"], summary="Sessions (newest first)")
def list_sessions(link: Link, subject: Optional[str] = None) -> list[dict]:
    return _guard(lambda: _cat(link).sessions(subject=subject))


@router.post("/sessions", tags=["sessions"], status_code=201, summary="Open a session (and file the next trials under it)")
def post_session(link: Link, body: SessionIn) -> dict:
    s = _guard(lambda: _cat(link).add_session(subject=body.subject, operator=body.operator, notes=body.notes, date=body.date))
    if body.activate:
        link.use_session(s["id"])
    return {**s, "active": link.active_session == s["id"]}


@router.put("/sessions/active", tags=["sessions"], summary="The session this console files its next trials under")
def put_active_session(link: Link, body: ActiveSession) -> dict:
    _guard(lambda: link.use_session(body.session))
    return {"session": link.active_session}


@router.get("/sessions/{session_id:int}", tags=["sessions"], summary="One session")
def get_session(link: Link, session_id: RowId) -> dict:
    return _guard(lambda: _cat(link).session(session_id))


@router.patch("/sessions/{session_id:int}", tags=["sessions"], summary="Notes, operator, close a session")
def patch_session(link: Link, session_id: RowId, body: SessionPatch) -> dict:
    return _guard(lambda: _cat(link).update_session(session_id, **body.model_dump(exclude_none=True)))


# -- presets ---------------------------------------------------------------------------------
def _subject_arg(link, subject: str | None):
    if subject == "lab":
        return None
    if subject is not None:
        return subject
    if link.active_session is None:
        return None
    return _cat(link).session(link.active_session).get("subject_id")


@router.get("/presets", tags=["presets"], summary="Gain presets: lab-wide and the subject's (default: the active session's subject)")
def list_presets(link: Link, subject: Optional[str] = None) -> list[dict]:
    return _guard(lambda: _cat(link).presets(subject=_subject_arg(link, subject)))


@router.post("/presets", tags=["presets"], status_code=201, summary="Save the current gains (with changes) as a named preset")
def post_preset(link: Link, body: PresetIn) -> dict:
    gains = {**link.runtime.gains.current.to_dict(), **(body.gains.model_dump(exclude_none=True) if body.gains else {})}
    return _guard(lambda: _cat(link).save_preset(body.name, gains, subject=_subject_arg(link, body.subject), source="api"))


@router.get("/presets/{name}", tags=["presets"], summary="One preset")
def get_preset(link: Link, name: str, subject: Optional[str] = None) -> dict:
    return _guard(lambda: _cat(link).preset(name, subject=_subject_arg(link, subject)))


@router.post("/presets/{name}/load", tags=["presets"], summary="Load a preset into the live gains (the engine slews to them)")
def load_preset(link: Link, name: str, subject: Optional[str] = None) -> dict:
    p = _guard(lambda: _cat(link).preset(name, subject=_subject_arg(link, subject)))
    link.runtime.gains.update(f"preset:{name}", **p["gains"])
    return link.runtime.gains.current.to_dict()


@router.delete("/presets/{name}", tags=["presets"], status_code=204, summary="Delete a preset")
def delete_preset(link: Link, name: str, subject: Optional[str] = None) -> None:
    _guard(lambda: _cat(link).delete_preset(name, subject=_subject_arg(link, subject)))


# -- trials (history) --------------------------------------------------------------------------
@router.get("/trials", tags=["trials"], summary="Trial history, filtered and sorted")
def list_trials(
    link: Link,
    subject: Optional[str] = None,
    session: Optional[int] = Query(None, ge=1, le=ROW_ID_MAX),
    date: Optional[IsoDate] = Query(None, description="YYYY-MM-DD"),
    controller: Optional[Literal["mip", "sac"]] = None,
    status: Optional[Literal["running", "done", "interrupted"]] = None,
    sort: Literal[TRIAL_SORT_KEYS] = "started",  # type: ignore[valid-type]
    order: Literal["asc", "desc"] = "desc",
    limit: int = Query(500, ge=1, le=10000),
) -> list[dict]:
    return _guard(lambda: _cat(link).trials(subject=subject, session=session, date=date, controller=controller, status=status, sort=sort, descending=order == "desc", limit=limit))


@router.get("/trials/compare", tags=["trials"], summary="Two trials side by side: curves aligned by gait cycle, metrics")
def compare_trials(link: Link, a: str, b: str, n: int = Query(101, ge=11, le=501)) -> dict:
    from ._curves import cycle_curves

    out = {}
    for key, tid in (("a", a), ("b", b)):
        t = _guard(lambda: _cat(link).trial(tid, details=False))
        data = link.data(tid)
        out[key] = {"trial": t, "curves": cycle_curves(data, n=n) if data is not None else None}
    return _clean(out)


@router.get("/trials/warm-start", tags=["trials"], summary="The warm start the next trial on this leg and pilot is offered (null: none)")
def get_warm_start(link: Link, leg: str = "1dof", pilot: str = "sine") -> Optional[dict]:
    from ._warm import warm_start_offer

    return _guard(lambda: warm_start_offer(link, leg=leg, pilot=pilot))


@router.get("/trials/{trial_id}", tags=["trials"], summary="One trial: row, files, gain changes, events")
def get_trial(link: Link, trial_id: str) -> dict:
    return _guard(lambda: _cat(link).trial(trial_id))


@router.put("/trials/{trial_id}/notes", tags=["trials"], summary="The trial's notes")
def put_trial_notes(link: Link, trial_id: str, body: NotesIn) -> dict:
    _guard(lambda: _cat(link).trial(trial_id, details=False))
    _guard(lambda: _cat(link).update_trial(trial_id, notes=body.notes))
    return {"id": trial_id, "notes": body.notes}


@router.get("/trials/{trial_id}/series", tags=["trials"], summary="Decimated angle and τ_h series and per-cycle curves from the .rrd")
def get_trial_series(link: Link, trial_id: str, points: int = Query(800, ge=10, le=20000)) -> dict:
    from ._curves import cycle_curves, time_series

    _guard(lambda: _cat(link).trial(trial_id, details=False))
    data = link.data(trial_id)
    if data is None:
        raise HTTPException(404, f"trial {trial_id!r} has no readable recording")
    return _clean({"series": time_series(data, points=points), "curves": cycle_curves(data)})


@router.get(
    "/trials/{trial_id}/files/{file_id}",
    tags=["trials"],
    summary="Download one of the trial's files",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def get_trial_file(link: Link, trial_id: str, file_id: RowId):
    f = _guard(lambda: _cat(link).file(file_id))
    if f["trial_id"] != trial_id:
        raise HTTPException(404, f"file {file_id} is not a file of trial {trial_id!r}")
    from pathlib import Path

    p = Path(f["path"])
    if not p.is_file():
        raise HTTPException(410, f"{p.name} is no longer on disk")
    return FileResponse(p, media_type="application/octet-stream", filename=p.name)


@router.post("/trials/{trial_id}/viewer", tags=["trials"], summary="Open the trial's recording in the Rerun web viewer (127.0.0.1)")
def open_viewer(link: Link, trial_id: str) -> dict:
    rrds = [f for f in _guard(lambda: _cat(link).files(trial_id)) if f["kind"] == "rrd"]
    if not rrds:
        raise HTTPException(404, f"trial {trial_id!r} has no recording")
    try:
        url = link.web_viewer().open(rrds[0]["path"])
    except (RuntimeError, ValueError, OSError) as exc:
        raise HTTPException(503, str(exc)) from None
    return {"id": trial_id, "url": url, "file": rrds[0]["path"]}

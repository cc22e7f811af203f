"""Gain presets and predictor warm starts as the live console uses them.

Warm start, generically: a trial's learned predictor state is a file of kind
``warm_start`` in the catalogue (any format the predictor writes; its size and
sha256 are kept).  The next trial of the same subject, leg and pilot kind is
offered the newest such file of a finished trial; the operator chooses, and the
trial row says ``predictor_start`` = ``warm`` (with ``warm_start_from``) or
``cold``.  The live console writes the file at the stop of a MIP trial with the
robust predictor (``<trial_id>.warm.json`` beside the .rrd, console/live/_warm.py)
and looks a chosen one up here (:func:`load_warm_start`, its ``warm_start_source``).
"""

from __future__ import annotations

import math
from pathlib import Path

from ._store import Catalog

__all__ = ["gain_preset_of", "load_warm_start", "warm_start_offer"]


def _same(a: dict, b: dict) -> bool:
    return set(a) == set(b) and all(math.isclose(float(a[k]), float(b[k]), rel_tol=1e-12, abs_tol=1e-12) for k in a)


def gain_preset_of(cat: Catalog, gains: dict, *, subject: int | None) -> str | None:
    """The name of a preset (the subject's first, then lab-wide) whose gains equal ``gains``, or None."""
    for p in cat.presets(subject=subject):
        if _same(p["gains"], gains):
            return p["name"]
    return None


def warm_start_offer(link, *, leg: str, pilot: str) -> dict | None:
    """The warm start the next trial of the active session's subject on ``leg`` with ``pilot`` is offered, or None.

    The newest stored state of a finished trial (``Catalog.warm_start_for``), or the
    console's just-stopped trial's while the writer thread still finalises its row.

    Returns:
        ``{"trial_id", "file_id", "path", "sha256", "started"}`` (``file_id``, ``sha256``
        None for a trial still being filed).
    """
    cat = link.catalog
    if cat is None or link.active_session is None:
        return None
    subject = cat.session(link.active_session).get("subject_id")
    if subject is None:
        return None
    offer = cat.warm_start_for(subject=subject, leg=leg, pilot=pilot)
    fresh = _fresh(link, leg=leg, pilot=pilot)
    if fresh is not None and (offer is None or fresh[2] >= float(offer["started"] or 0.0)):
        return {"trial_id": fresh[0], "file_id": None, "path": fresh[1], "sha256": None, "started": fresh[2]}
    return offer


def _fresh(link, *, leg: str, pilot: str, trial_id: str | None = None) -> tuple[str, str, float] | None:
    """(trial id, state file, started) of the console's just-stopped trial of the active session, whose row the
    writer thread may still be finalising (its .rrd read back), or None."""
    last, filed = dict(link.runtime.last_trial or {}), link.last or {}
    path = last.get("warm_start_file")
    if not path or filed.get("id") != last.get("id") or filed.get("session_id") != link.active_session:
        return None
    if trial_id is not None and last["id"] != trial_id:
        return None
    if last.get("leg", "1dof") != leg or last.get("pilot") != pilot:
        return None
    return last["id"], path, float(last.get("started") or 0.0)


def load_warm_start(link, ref: str, *, leg: str, pilot: str):
    """The warm start ``ref`` names for the next trial on ``leg`` with ``pilot`` (``Runtime.warm_start_source``).

    Args:
        link: the console's :class:`~console.catalog.CatalogLink`.
        ref: a catalogue trial id, or ``"offer"`` (the newest state of the active
            session's subject on this leg and pilot, :func:`warm_start_offer`).

    Returns:
        A :class:`console.live._warm.WarmStart` (state read from its file).

    Raises:
        ParameterError naming the field: no catalogue, no offer, an unknown trial, a trial
        of another subject (``warm_start.subject``), leg (``warm_start.leg``) or pilot
        (``warm_start.pilot``), no stored state, a file changed since it was filed.
        The state's own meta (pilot parameters, leg, preset) is checked by the runtime
        against the trial (:func:`console.live._warm.check_warm_state`).
    """
    from backend.control.robust import read_state_file
    from backend.params import ParameterError
    from console.live._warm import WarmStart

    from ._store import file_digest

    cat = link.catalog
    if cat is None:
        raise ParameterError("warm_start", ref, f"null: the trial catalogue is unavailable ({link.error})")
    session = cat.session(link.active_session) if link.active_session is not None else {}
    subject, code = session.get("subject_id"), session.get("subject")
    sha = None
    if ref == "offer":
        if subject is None:
            raise ParameterError("warm_start", ref, "a catalogue trial id, or 'offer' once a session of a subject is active (POST /api/sessions)")
        offer = warm_start_offer(link, leg=leg, pilot=pilot)
        if offer is not None:
            tid, path, sha = offer["trial_id"], offer["path"], offer["sha256"]
        else:
            raise ParameterError("warm_start", ref, f"a stored predictor state: subject {code} has none on the {leg} leg with pilot {pilot!r} yet (a MIP trial with the robust predictor stores one at its stop)")
    else:
        try:
            row = cat.trial(ref)
        except KeyError:
            raise ParameterError("warm_start", ref, "the id of a trial in the catalogue, or 'offer'") from None
        if row.get("subject_id") != subject:
            raise ParameterError("warm_start.subject", row.get("subject"), f"{code!r} (the active session's subject): a predictor learned with another person is not used")
        if row.get("leg") != leg:
            raise ParameterError("warm_start.leg", row.get("leg"), f"{leg!r} (this trial's leg)")
        if row.get("pilot") != pilot:
            raise ParameterError("warm_start.pilot", row.get("pilot"), f"{pilot!r} (this trial's pilot)")
        files = [f for f in row["files"] if f["kind"] == "warm_start"]
        fresh = _fresh(link, leg=leg, pilot=pilot, trial_id=ref)
        if files:
            tid, path, sha = ref, files[-1]["path"], files[-1]["sha256"]
        elif fresh is not None:
            tid, path = fresh[:2]
        else:
            raise ParameterError("warm_start", ref, "a trial with a stored predictor state (a MIP trial with the robust predictor stores one at its stop)")
    try:
        state = read_state_file(path)
    except ParameterError as exc:
        raise ParameterError("warm_start", ref, exc.allowed, f"trial {tid}: {path}") from None
    if sha and file_digest(Path(path))[1] != sha:
        raise ParameterError("warm_start", ref, f"an unchanged state file: {path} differs from the one filed (sha256)")
    return WarmStart(state=state, trial_id=tid, path=str(path))

"""Predictor warm start in the live console: what a state names, checking one against a trial, saving one at stop.

A robust predictor's learned state (``backend.control.robust``, docs/ROBUSTNESS.md §3)
names the pilot, the leg and the preset it was learned on (``meta``, as
:func:`sim.warm_start.trial_meta` writes it).  The console

* checks a state against the trial about to start (:func:`check_warm_state`, in the
  caller's thread: a mismatch is a ParameterError naming the field down to the
  parameter, ``warm_start.meta.pilot.amplitude``), and hands it to the engine in
  the :class:`~console.live.spec.TrialSpec`; the engine's build calls ``from_state``
  (with the same meta) before the first tick;
* at the stop of a MIP trial with the robust predictor asks the engine for the
  state (command ``predictor_state``: the engine copies it in its command thread,
  never in the control loop) and writes it beside the .rrd as
  ``<trial_id>.warm.json`` (:func:`save_predictor_state`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from backend.params import ParameterError

from .spec import TrialSpec

__all__ = ["WARM_SUFFIX", "WarmStart", "check_warm_state", "predictor_meta", "save_predictor_state"]

WARM_SUFFIX = ".warm.json"
"""A trial's predictor state file: ``<trial_id>.warm.json`` beside its .rrd."""


@dataclass(frozen=True)
class WarmStart:
    """A warm start chosen for the next trial (what a ``Runtime.warm_start_source`` returns)."""

    state: dict
    """The predictor state (``RobustPredictor.to_state()``)."""
    trial_id: str
    """The trial it was learned in (the next trial's ``warm_start_from``)."""
    path: str | None = None
    """The file it was read from."""


class _RigPilot:
    """The pilot of a rig trial is a person: the state names the plant only."""

    def __init__(self, plant: str) -> None:
        self.plant = plant

    def describe(self) -> dict:
        return {"kind": "rig", "plant": self.plant}


def predictor_meta(spec: TrialSpec, *, pilot=None, leg=None) -> dict:
    """The ``meta`` a state of this trial names: ``{pilot: describe(), leg: LegParams.to_dict(), preset}``, JSON-normal.

    Args:
        spec: the trial (1-DOF leg).
        pilot: the plant's pilot object (default: built from ``spec`` as the engine builds it).
        leg: the plant's LegParams (default: the preset's leg with the live coupling knobs).
    """
    from sim.warm_start import trial_meta

    from ._build import live_leg, live_pilot

    if leg is None:
        leg = live_leg(spec)[0]
    if pilot is None:
        pilot = live_pilot(spec) if spec.plant == "sim" else _RigPilot(spec.plant)
    # JSON-normal (tuples -> lists): a state read back from its file compares equal
    return json.loads(json.dumps(trial_meta(pilot=pilot, leg=leg, preset=spec.preset)))


def _first_difference(got, want, name: str) -> tuple[str, object, object] | None:
    if isinstance(got, dict) and isinstance(want, dict):
        for k in list(want) + [k for k in got if k not in want]:
            d = _first_difference(got.get(k), want.get(k), f"{name}.{k}")
            if d is not None:
                return d
        return None
    return None if got == want else (name, got, want)


def check_warm_state(state: dict, spec: TrialSpec, *, source: str, dt: float) -> None:
    """Refuse a state that does not fit this trial (ParameterError naming the field); return quietly if it does.

    Checks the format, version and grid (as ``RobustPredictor.from_state`` does, on a
    predictor of the trial's parameters) and then the meta, key by key, naming the
    first parameter that differs (``warm_start.meta.leg.k_c``, ``warm_start.meta.preset``).

    Args:
        state: a ``RobustPredictor.to_state()`` dict.
        spec: the trial about to start.
        source: where the state comes from (a trial id, a path), for the message.
        dt: control period (s).
    """
    from backend.control import PredictorParams
    from backend.control.robust import RobustPredictor

    try:
        RobustPredictor(PredictorParams(mode="robust"), dt=dt).from_state(state)
    except ParameterError as exc:
        field = "warm_start" + exc.field[len("warm-start"):] if exc.field.startswith("warm-start") else exc.field
        raise ParameterError(field, exc.value, f"{exc.allowed} (state of {source})") from None
    want = predictor_meta(spec)
    for key in ("preset", "leg", "pilot"):
        d = _first_difference(state.get("meta", {}).get(key), want[key], f"warm_start.meta.{key}")
        if d is not None:
            field, got, wanted = d
            raise ParameterError(field, got, f"{wanted!r} (this trial's): the state of {source} was learned on another {key}")


def save_predictor_state(client, recordings: Path, trial_id: str, *, timeout: float = 5.0) -> tuple[Path | None, str | None]:
    """Ask the engine for the just-stopped trial's predictor state; write it as ``<recordings>/<trial_id>.warm.json``.

    Returns:
        (path, None) when written; (None, why) when not (the engine refused, it had
        learned nothing, the disk failed): a trial's stop never fails because of it.
    """
    from backend.control.robust import write_state_file
    from backend.telemetry import CommandError

    try:
        reply = client.call("predictor_state", timeout=timeout)
    except CommandError as exc:
        return None, f"no predictor state: {exc}"
    state = reply.get("state")
    if not state or not state.get("cycles_learned"):
        return None, "no predictor state: the predictor learned no cycle"
    path = Path(recordings) / f"{trial_id}{WARM_SUFFIX}"
    try:
        write_state_file(path, state)
    except OSError as exc:
        return None, f"predictor state not written: {exc}"
    return path, None


def engine_predictor_state(host) -> dict:
    """(Engine process, command thread) The running or just-stopped trial's predictor state, for ``predictor_state``.

    The safe point: a running trial's predictor learns in the control thread (a
    ``learn_async`` result is applied inside ``step``), so only its
    :meth:`~backend.control.robust.RobustPredictor.snapshot` -- a few references,
    O(1) -- is taken there, between two ticks; the dict (a few thousand floats) is
    built here.  A stopped trial's predictor is stepped by no one: a learning
    result still in flight is applied here first (``settle``), then copied.

    Args:
        host: the :class:`~console.live.engine_proc.EngineHost`.

    Returns:
        ``{"state": to_state(meta), "trial": number, "running": bool}``.
    """
    def grab():  # control thread, between two ticks: references only
        eng = host.engine
        if eng is None:
            return None
        snap = eng.predictor.snapshot() if hasattr(eng.predictor, "snapshot") else None
        return eng, host.spec, snap

    running = host._in_loop(grab)
    if running is not None:
        eng, spec, snap = running
    elif host.stopped is not None:
        (eng, spec), snap = host.stopped, None
    else:
        raise RuntimeError("no trial has run in this engine: no predictor state")
    pred = eng.predictor
    if not hasattr(pred, "to_state"):
        raise RuntimeError(f"the {spec.predictor!r} predictor keeps no state to start from (only 'robust' does)")
    if snap is None:
        try:
            pred.settle()
        except Exception:  # a failed learning job: the state before it
            pass
        snap = pred.snapshot()
    plant = eng.plant
    sim = spec.plant == "sim"
    meta = predictor_meta(spec, pilot=plant.pilot if sim else None, leg=plant.leg if sim else None)
    return {"state": pred.to_state(meta, snapshot=snap), "trial": host.trial, "running": running is not None}


class WarmStartLifecycle:
    """The warm-start part of :class:`~console.live.trials.TrialLifecycle` (uses its runtime's attributes).

    ``warm_start_source``: ``(ref, *, leg, pilot) -> WarmStart`` -- where a trial's
    ``warm_start`` (a trial id, or ``"offer"``) is looked up; the trial catalogue
    sets it (:func:`console.catalog.attach`).  None: no warm start can be chosen.
    """

    warm_start_source = None

    def _choose_warm_start(self, ref: str | None, *, leg: str, pilot: str, predictor: str, walking: bool) -> WarmStart | None:
        """Look ``ref`` up (before the trial's lock: it reads the catalogue and a file); None for a cold start."""
        if ref is None:
            return None
        if walking or predictor != "robust":
            raise ParameterError("warm_start", ref, f"null for the {predictor!r} predictor on the {leg} leg (only the 1-DOF leg's 'robust' predictor stores a learned state)")
        if self.warm_start_source is None:
            raise ParameterError("warm_start", ref, "null: this console has no trial catalogue to take a predictor state from (mipexo serve --catalog)")
        return self.warm_start_source(ref, leg=leg, pilot=pilot)

    def _keep_predictor_state(self, trial: dict) -> None:
        """At the stop of a MIP trial with the robust predictor: its state beside the .rrd (``trial["warm_start_file"]``)."""
        trial["warm_start_file"] = None
        if trial.get("predictor") != "robust" or trial.get("controller") != "mip" or trial.get("leg", "1dof") != "1dof":
            return
        path, why = save_predictor_state(self.client, self.recordings, trial["id"])
        trial["warm_start_file"] = str(path.resolve()) if path is not None else None
        if why:
            trial["warm_start_note"] = why

"""The gain and knob store: names the console accepts, the simulation knobs, and their sync to the engine.

Gains from sliders and from the API go through one :class:`~backend.gains.GainStore`
(``Runtime.gains``) and the simulation knobs through another (``Runtime.sim``);
:class:`KnobSync` sends every accepted change to the engine process, writes it
into the recording and announces it as an event.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

from backend.gains import GainChange, GainStore
from backend.params import param
from backend.safety import FAULT_CODES
from backend.telemetry import CommandError

from .events import Event

__all__ = ["CONTROLLERS", "PILOTS", "PREDICTORS", "TWO_LINK_MODEL_ERROR", "FAULT_NAMES", "MODE_NAMES", "SimKnobs", "LiveStore", "KnobSync"]

CONTROLLERS = ("mip", "sac")
PILOTS = ("sine", "multi")
"""Pilots of the 1-DOF leg; the two-link leg always walks with the gait pilot ("gait")."""
PREDICTORS = ("ilc", "paper")
TWO_LINK_MODEL_ERROR = 0.2
"""Initial model error of a console started with ``--leg two-link`` (the HUALEX study's default, docs/HUALEX.md)."""
FAULT_NAMES = {v: k for k, v in FAULT_CODES.items()}
MODE_NAMES = {1: "mip", 2: "sac"}


def _sim_knobs_class():
    from sim.rig_like import SimLive

    @dataclass(frozen=True)
    class SimKnobs(SimLive):
        """The simulation knobs of the console: :class:`sim.rig_like.SimLive` plus the walking speed."""

        speed: float = param(1.0, lo=0.4, hi=1.2, unit="m/s", doc="walking speed of the gait pilot (two-link leg); cadence follows (sim.gait), blended in over 1 s", live=True)

    SimKnobs.__module__ = __name__
    SimKnobs.__qualname__ = "SimKnobs"
    return SimKnobs


SimKnobs = _sim_knobs_class()

LiveStore = GainStore
"""The simulation knobs live in the same kind of store as the gains (validated, logged, atomic)."""


class KnobSync:
    """Gain and simulation-knob changes -> engine, recording, events (a part of :class:`~console.live.runtime.Runtime`)."""

    def _on_gains(self, changes: list[GainChange]) -> None:
        if not changes:
            return
        with self._lock:
            self._gain_seq += 1
            seq = self._gain_seq
            self._gain_pending.append((seq, time.monotonic()))
            values = self.gains.current.to_dict()
        if self.client is not None and self.started:
            try:
                self.client.call("gains", values=values, seq=seq, source=changes[0].source, timeout=2.0)
            except CommandError as exc:
                self._emit(Event(time.time(), "fault", "console", f"gains not applied: {exc}"))
        rec = self._recorder
        if rec is not None:
            rec.log_gain_changes(changes)
        text = ", ".join(f"{c.name} {c.old:g} -> {c.new:g}" for c in changes)
        self._emit(Event(time.time(), "gain", changes[0].source, text, {"changes": [dataclasses.asdict(c) for c in changes], "seq": seq}))

    def _on_sim(self, changes: list[GainChange]) -> None:
        if not changes:
            return
        values = {c.name: c.new for c in changes if c.name != "model_error"}
        if values and self.client is not None and self._trial is not None and self.plant == "sim":
            try:
                self.client.call("sim", values=values, timeout=2.0)
            except CommandError as exc:
                self._emit(Event(time.time(), "fault", "console", f"simulation parameters not applied: {exc}"))
        rec = self._recorder
        if rec is not None:
            rec.log_gain_changes(changes)
        text = ", ".join(f"{c.name} {c.old:g} -> {c.new:g}" for c in changes)
        if any(c.name == "model_error" for c in changes):
            text += " (model error applies from the next trial)"
        self._emit(Event(time.time(), "sim", changes[0].source, text, {"changes": [dataclasses.asdict(c) for c in changes]}))


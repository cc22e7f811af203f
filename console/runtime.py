"""The console-side runtime: engine process, ring reader, gain store, trial lifecycle, recorder.

One :class:`Runtime` per console.  The API and the viser view both talk to it
(and only to it), so sliders and HTTP share one gain store and see the same
trial.  Threads:

* the **heartbeat** thread: one heartbeat to the engine every 100 ms.
* the **pump** thread (every ``pump_period``): drains the
  ring into the history buffer and the trial recorder, flushes the recorder
  (~100 ms), reads the engine status, turns fault changes into events and
  measures the slider->engine latency (gain command sent -> first tick that
  carries its sequence number).
* callers' threads (uvicorn's thread pool, viser's callbacks): gains, trials,
  e-stop.  Trial start/stop and recorder changes are serialised by one lock.

Every gain or simulation-parameter change, mark and fault is an :class:`Event`
that goes into the recording and to every subscriber (WebSocket clients, the
viser view).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import multiprocessing as mp
import os
import re
import secrets
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from backend.gains import GainChange, GainStore
from backend.params import ParameterError, param
from backend.realtime import RATE_MAX, RATE_MIN
from backend.safety import FAULT_CODES
from backend.telemetry import SAMPLE_DTYPE, CommandClient, CommandError, SampleRing, StatusBlock

from .engine_proc import LEGS, EngineConfig, TrialSpec
from .security import current_principal

__all__ = ["Runtime", "LiveStore", "Event", "Conflict", "SimKnobs", "CONTROLLERS", "PILOTS", "PREDICTORS", "LEGS", "TWO_LINK_MODEL_ERROR"]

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


class Conflict(RuntimeError):
    """The request does not fit the current state (a trial is running, a fault is latched)."""


@dataclass(frozen=True)
class Event:
    """Something an operator should see and the recording should keep."""

    time: float
    """Wall clock (s since the epoch)."""
    kind: str
    """"gain", "sim", "mark", "fault", "trial", "controller", "record"."""
    source: str
    text: str
    data: dict = field(default_factory=dict)
    who: dict | None = None
    """Who caused it: ``{"role", "address", "client"}`` (console.security), None for the console itself."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


LiveStore = GainStore
"""The simulation knobs live in the same kind of store as the gains (validated, logged, atomic)."""


class _History:
    """The newest ``capacity`` ring records (for plots and the WebSocket)."""

    def __init__(self, capacity: int) -> None:
        self.buf = np.zeros(capacity, dtype=SAMPLE_DTYPE)
        self.n = 0
        self.lock = threading.Lock()

    def extend(self, recs: np.ndarray) -> None:
        cap = len(self.buf)
        if len(recs) >= cap:
            recs = recs[-cap:]
        with self.lock:
            i = self.n % cap
            k = len(recs)
            first = min(k, cap - i)
            self.buf[i : i + first] = recs[:first]
            if k > first:
                self.buf[: k - first] = recs[first:]
            self.n += k

    def last(self, k: int) -> np.ndarray:
        cap = len(self.buf)
        with self.lock:
            k = min(k, self.n, cap)
            if k <= 0:
                return self.buf[:0].copy()
            end = self.n % cap
            if end >= k:
                return self.buf[end - k : end].copy()
            return np.concatenate((self.buf[cap - (k - end) :], self.buf[:end]))

    def since(self, count: int) -> tuple[np.ndarray, int]:
        """Records after the ``count``-th one (at most the capacity), and the new count."""
        with self.lock:
            n = self.n
        return self.last(n - count), n


class Runtime:
    """Engine process + console state.

    Args:
        plant: plant registry name ("sim"; "can" once the CAN plant exists).
        plant_kwargs: extra constructor arguments for that plant.
        rate: control rate (Hz), in [200, 2000].
        recordings: directory of the trial recordings.
        preset: simulated leg ("rig_like" or "paper").
        record: record trials from the start.
        heartbeat_timeout: engine goes safe after this long without a heartbeat (s).
        history_s: seconds of samples kept for plots.
        leg: the default leg of trials, "1dof" or "two-link" (a trial may ask for the other).
    """

    def __init__(
        self,
        *,
        plant: str = "sim",
        plant_kwargs: dict | None = None,
        rate: float = 1000.0,
        recordings: str | os.PathLike = "recordings",
        preset: str = "rig_like",
        record: bool = True,
        heartbeat_timeout: float = 0.5,
        history_s: float = 12.0,
        pump_period: float = 0.01,
        orphan_grace: float = 3.0,
        leg: str = "1dof",
    ) -> None:
        if leg not in LEGS:
            raise ParameterError("leg", leg, "one of " + ", ".join(map(repr, LEGS)))
        if not (isinstance(rate, (int, float)) and RATE_MIN <= rate <= RATE_MAX):
            raise ParameterError("rate", rate, f"in [{RATE_MIN:g}, {RATE_MAX:g}] Hz")
        from sim.rig_like import preset as _preset

        _preset(preset)  # validates the name
        self.plant = plant
        self.plant_kwargs = dict(plant_kwargs or {})
        self.rate = float(rate)
        self.dt = 1.0 / self.rate
        self.preset = preset
        self.recordings = Path(recordings)
        self.record = bool(record)
        self.heartbeat_timeout = heartbeat_timeout
        self.pump_period = pump_period
        self.orphan_grace = orphan_grace
        self.gains = GainStore()
        self.leg = leg
        self.sim = LiveStore(SimKnobs(model_error=TWO_LINK_MODEL_ERROR) if leg == "two-link" else SimKnobs())
        self.controller = "mip"
        self.pilot = "sine"
        self.predictor = "ilc"
        self.events: collections.deque[Event] = collections.deque(maxlen=500)
        self._subscribers: list[Callable[[Event], None]] = []
        self.history = _History(int(history_s * self.rate))
        self._lock = threading.RLock()
        self._trial: dict | None = None
        self._last_trial: dict | None = None
        self._recorder = None
        self._trial_no = 0
        self._gain_seq = 0
        self._gain_pending: collections.deque[tuple[int, float]] = collections.deque()
        self.gain_latencies: collections.deque[float] = collections.deque(maxlen=10000)
        self.gain_log: collections.deque[tuple[int, float, float]] = collections.deque(maxlen=10000)
        """(gain sequence number, console time it was sent, engine time of the first tick using it), CLOCK_MONOTONIC."""
        self._status: dict[str, float] = {}
        self._fault_code = 0
        self.fault_detail = ""
        self._stop = threading.Event()
        self._proc: mp.process.BaseProcess | None = None
        self.client: CommandClient | None = None
        self.ring: SampleRing | None = None
        self.status_block: StatusBlock | None = None
        self.reader = None
        self.engine_info: dict = {}
        self.started = False
        self.gains.subscribe(self._on_gains)
        self.sim.subscribe(self._on_sim)

    # -- lifecycle -------------------------------------------------------------
    def start(self, timeout: float = 20.0) -> "Runtime":
        """Create the shared memory, start the engine process and the pump thread."""
        if self.started:
            return self
        tag = secrets.token_hex(4)
        self.ring = SampleRing(1 << 16, name=f"mipexo-ring-{os.getpid()}-{tag}")
        self.status_block = StatusBlock(name=f"mipexo-status-{os.getpid()}-{tag}")
        ctx = mp.get_context("spawn")
        cmd_rx, cmd_tx = ctx.Pipe(duplex=False)
        rep_rx, rep_tx = ctx.Pipe(duplex=False)
        cfg = EngineConfig(
            ring_name=self.ring.name,
            status_name=self.status_block.name,
            rate=self.rate,
            heartbeat_timeout=self.heartbeat_timeout,
            orphan_grace=self.orphan_grace,
        )
        from . import engine_proc

        self._proc = ctx.Process(target=engine_proc.main, args=(cfg, cmd_rx, rep_tx), name="mipexo-engine", daemon=True)
        self._proc.start()
        cmd_rx.close()
        rep_tx.close()
        self.client = CommandClient(cmd_tx, rep_rx)
        self.reader = self.ring.reader()
        self._pump = threading.Thread(target=self._pump_loop, name="mipexo-pump", daemon=True)
        self._pump.start()
        self._beat = threading.Thread(target=self._heartbeat_loop, name="mipexo-heartbeat", daemon=True)
        self._beat.start()
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.engine_info = self.client.call("ping", timeout=max(0.1, deadline - time.monotonic()))
                break
            except CommandError:
                if time.monotonic() > deadline or not self._proc.is_alive():
                    self.close()
                    raise
        self.started = True
        # the engine's store starts at the defaults; give it the console's
        self.client.call("gains", values=self.gains.current.to_dict(), seq=0, source="console")
        return self

    def close(self) -> None:
        """Stop any trial (closing its recording), stop the engine process, free the shared memory."""
        if self._stop.is_set():
            return
        try:
            if self._trial is not None:
                self.stop_trial(source="shutdown")
        except Exception:
            pass
        try:
            if self.client is not None and self._proc is not None and self._proc.is_alive():
                self.client.call("shutdown", timeout=2.0)
        except CommandError:
            pass
        self._stop.set()
        if self._proc is not None:
            self._proc.join(3.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(2.0)
        if self.client is not None:
            self.client.close()
        if self._recorder is not None:
            self._recorder.close("console closed")
            self._recorder = None
        for seg in (self.ring, self.status_block):
            if seg is not None:
                seg.close()
        self.started = False

    def __enter__(self) -> "Runtime":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def engine_alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    # -- events ----------------------------------------------------------------
    def subscribe(self, fn: Callable[[Event], None]) -> None:
        """``fn(event)`` for every event, called in the thread that caused it; must not block."""
        self._subscribers.append(fn)

    def unsubscribe(self, fn: Callable[[Event], None]) -> None:
        try:
            self._subscribers.remove(fn)
        except ValueError:
            pass

    def emit_event(self, kind: str, text: str, data: dict | None = None, *, source: str = "console") -> None:
        """Record an event from outside the runtime (e.g. a change of control, console.security)."""
        self._emit(Event(time.time(), kind, source, text, dict(data or {})))

    def _emit(self, ev: Event) -> None:
        who = current_principal() if ev.who is None else None
        if who is not None:
            ev = dataclasses.replace(ev, who=who.to_dict())
        self.events.append(ev)
        rec = self._recorder
        by = f" [{who.label}]" if who is not None else ""
        if rec is not None and (ev.kind not in ("gain", "sim") or by):  # gain values are logged by log_gain_changes; who changed them here
            rec.log_text(f"[{ev.kind}] {ev.source}{by}: {ev.text}", level="WARN" if ev.kind == "fault" else "INFO")
        for fn in list(self._subscribers):
            try:
                fn(ev)
            except Exception:
                pass

    # -- gains -------------------------------------------------------------------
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

    # -- trials ------------------------------------------------------------------
    @property
    def trial(self) -> dict | None:
        return dict(self._trial) if self._trial is not None else None

    def start_trial(
        self,
        *,
        controller: str | None = None,
        plant: str | None = None,
        pilot: str | None = None,
        predictor: str | None = None,
        leg: str | None = None,
        speed: float | None = None,
        source: str = "api",
    ) -> dict:
        """Start a trial; raises Conflict if one is running or a fault is latched, ParameterError on bad names.

        ``leg`` ("1dof" or "two-link", default: the console's) picks the leg; the
        two-link leg walks with the gait pilot at ``speed`` (m/s, default: the
        simulation knob ``speed``, which this sets).
        """
        leg = leg or self.leg
        if leg not in LEGS:
            raise ParameterError("leg", leg, "one of " + ", ".join(map(repr, LEGS)))
        controller = controller or self.controller
        if leg == "two-link":
            if pilot not in (None, "gait"):
                raise ParameterError("pilot", pilot, "'gait' for the two-link leg")
            pilot = "gait"
        else:
            pilot = pilot or self.pilot
        predictor = predictor or self.predictor
        plant = plant or self.plant
        if controller not in CONTROLLERS:
            raise ParameterError("controller", controller, "one of " + ", ".join(map(repr, CONTROLLERS)))
        if leg == "1dof" and pilot not in PILOTS:
            raise ParameterError("pilot", pilot, "one of " + ", ".join(map(repr, PILOTS)))
        if leg == "two-link" and plant != "sim":
            raise ParameterError("leg", leg, "'1dof' with this plant (the two-link leg is simulated only)")
        if predictor not in PREDICTORS:
            raise ParameterError("predictor", predictor, "one of " + ", ".join(map(repr, PREDICTORS)))
        if plant != self.plant:
            raise ParameterError("plant", plant, f"{self.plant!r} (the plant this console was started with)")
        with self._lock:
            if self._trial is not None:
                raise Conflict(f"trial {self._trial['id']} is running: stop it first")
            fault = self.fault
            if fault is not None:
                raise Conflict(f"fault {fault!r} is latched: reset it first")
            if speed is not None and float(speed) != self.sim.current.speed:
                self.sim.update(source, speed=float(speed))  # validated; an event, logged below in the recording
            no = self._trial_no + 1
            trial_id = f"{time.strftime('%Y%m%d-%H%M%S')}-trial{no:03d}-{controller}"
            plant_kwargs = dict(self.plant_kwargs)
            if plant == "can" and self.record and "log_path" not in plant_kwargs:
                # the rig's CAN traffic beside the trial's .rrd (python-can log)
                self.recordings.mkdir(parents=True, exist_ok=True)
                plant_kwargs["log_path"] = str((self.recordings / f"{trial_id}.can.log").resolve())
            tspec = TrialSpec(
                controller=controller,
                predictor=predictor,
                pilot=pilot,
                plant=plant,
                plant_kwargs=plant_kwargs,
                preset=self.preset,
                sim=self.sim.current.to_dict(),
                gains=self.gains.current.to_dict(),
                gain_seq=self._gain_seq,
                leg=leg,
            )
            self._trial = {
                "id": trial_id,
                "number": no,
                "controller": controller,
                "pilot": pilot,
                "predictor": predictor,
                "plant": plant,
                "leg": leg,
                "preset": self.preset if plant == "sim" and leg == "1dof" else None,
                "started": time.time(),
                "rate": self.rate,
                "recording": None,
            }
            self._gain_pending.clear()  # the trial starts with the current gains applied
            if self.record:  # before the first tick, so that the recording has every tick
                self._open_recorder()
            try:
                self.client.call("start_trial", spec=tspec, trial=no, timeout=20.0)
            except CommandError as exc:
                rec, self._recorder = self._recorder, None
                self._trial = None
                if rec is not None:
                    rec.close("trial did not start")
                    try:
                        rec.path.unlink()
                    except OSError:
                        pass
                raise Conflict(str(exc)) from exc
            self._trial_no = no
            self.controller, self.predictor = controller, predictor
            if leg == "1dof":
                self.pilot = pilot
            walk = f" at {self.sim.current.speed:g} m/s" if leg == "two-link" else ""
            self._emit(Event(time.time(), "trial", source, f"trial {trial_id} started ({controller}, {leg} leg, {pilot} pilot{walk}, {plant})", {"id": trial_id, "leg": leg}))
            return dict(self._trial)

    def _trial_meta(self) -> dict:
        from sim.rig_like import preset as _preset

        meta = dict(self._trial or {})
        meta["gains"] = self.gains.current.to_dict()
        meta["sim"] = self.sim.current.to_dict()
        meta["leg_kind"] = meta.get("leg", "1dof")
        if meta["leg_kind"] == "two-link":
            from sim.gait import GaitParams
            from sim.two_link import TwoLinkParams

            s = self.sim.current
            meta["leg"] = TwoLinkParams().replace(k_c=s.k_c, k_b=s.k_b).to_dict()
            meta["sensors"] = "ideal (docs/HUALEX.md)"
            meta["pilot_params"] = GaitParams(speed=s.speed).to_dict()
            meta["model_error"] = s.model_error
        elif self.plant == "sim":
            leg, sensors = _preset(self.preset)
            meta["leg"] = leg.replace(k_c=self.sim.current.k_c, k_b=self.sim.current.k_b).to_dict()
            meta["sensors"] = sensors.to_dict()
        meta["engine"] = {"rate": self.rate, "realtime": self.engine_info.get("rt"), "detail": self.engine_info.get("rt_detail")}
        return meta

    def _open_recorder(self) -> None:
        from .recorder import TrialRecorder

        t = self._trial
        assert t is not None
        stem = t["id"]
        k = 1
        while (self.recordings / f"{stem}.rrd").exists():
            k += 1
            stem = f"{t['id']}-part{k}"
        path = self.recordings / f"{stem}.rrd"
        leg_length = 0.43
        if self.plant == "sim":
            from sim.rig_like import preset as _preset

            leg_length = _preset(self.preset)[0].length
        rec = TrialRecorder(path, trial_id=stem, meta=self._trial_meta(), dt=self.dt, leg_length=leg_length, leg=t.get("leg", "1dof"))
        rec.log_initial_gains({**self.gains.current.to_dict(), **self.sim.current.to_dict()}, t=self._latest_t())
        self._rec_trial = t["number"]
        self._recorder = rec
        t["recording"] = stem
        t.setdefault("recordings", []).append(stem)

    def _latest_t(self) -> float:
        last = self.history.last(1)
        return float(last["t"][0]) if len(last) else 0.0

    def stop_trial(self, *, source: str = "api") -> dict:
        """Stop the running trial; the recording is completed and closed.  Conflict if none runs."""
        with self._lock:
            if self._trial is None:
                raise Conflict("no trial is running")
            try:
                reply = self.client.call("stop_trial", timeout=5.0)
            except CommandError as exc:
                reply = {"ticks": None, "error": str(exc)}
            ticks = reply.get("ticks")
            rec_summary = None
            if self._recorder is not None:
                # let the pump drain the ring up to the engine's last tick
                deadline = time.monotonic() + 2.0
                while ticks and time.monotonic() < deadline:
                    if self._recorder.last_tick is not None and self._recorder.last_tick >= ticks - 1:
                        break
                    time.sleep(0.005)
                rec, self._recorder = self._recorder, None
                rec_summary = rec.close(f"stopped by {source}")
            trial = dict(self._trial)
            trial.update(stopped=time.time(), ticks=ticks, recording_summary=rec_summary)
            self._last_trial = trial
            self._trial = None
            self._emit(Event(time.time(), "trial", source, f"trial {trial['id']} stopped after {ticks} ticks", {"id": trial["id"], "summary": rec_summary}))
            return trial

    @property
    def last_trial(self) -> dict | None:
        return self._last_trial

    @property
    def active_leg(self) -> str:
        """The leg on screen: the running trial's, else the last trial's, else the console's default."""
        t = self._trial or self._last_trial
        return t.get("leg", "1dof") if t else self.leg

    def set_leg(self, leg: str, *, source: str = "api") -> None:
        """The default leg of the next trial (not while a trial runs)."""
        if leg not in LEGS:
            raise ParameterError("leg", leg, "one of " + ", ".join(map(repr, LEGS)))
        if leg == "two-link" and self.plant != "sim":
            raise ParameterError("leg", leg, "'1dof' with this plant (the two-link leg is simulated only)")
        self.leg = leg

    def set_controller(self, mode: str, *, source: str = "api") -> None:
        """MIP <-> SAC, also during a trial (the controller blends, no torque jump)."""
        if mode not in CONTROLLERS:
            raise ParameterError("controller", mode, "one of " + ", ".join(map(repr, CONTROLLERS)))
        if mode == self.controller:
            return
        self.client.call("set_mode", mode=mode, timeout=2.0)
        old, self.controller = self.controller, mode
        if self._trial is not None:
            self._trial["controller"] = mode
        self._emit(Event(time.time(), "controller", source, f"controller {old} -> {mode}", {"old": old, "new": mode}))

    def set_pilot(self, pilot: str, *, source: str = "api") -> None:
        if pilot not in PILOTS:
            raise ParameterError("pilot", pilot, "one of " + ", ".join(map(repr, PILOTS)))
        self.pilot = pilot

    def set_record(self, on: bool, *, source: str = "api") -> None:
        """Arm/disarm recording; during a trial this opens a new file / closes the current one."""
        with self._lock:
            on = bool(on)
            if on == self.record:
                return
            self.record = on
            if self._trial is not None:
                if on and self._recorder is None:
                    self._open_recorder()
                elif not on and self._recorder is not None:
                    rec, self._recorder = self._recorder, None
                    rec.close(f"recording switched off by {source}")
                    self._trial["recording"] = None
            self._emit(Event(time.time(), "record", source, "recording on" if on else "recording off"))

    def mark(self, note: str, *, source: str = "api") -> Event:
        """A note into the recording (and to every client)."""
        note = (note or "").strip() or "mark"
        ev = Event(time.time(), "mark", source, note[:500], {"t": self._latest_t()})
        self._emit(ev)
        return ev

    # -- safety ------------------------------------------------------------------
    def estop(self, *, source: str = "api", reason: str = "") -> dict:
        """Latch the e-stop (zero torque within one tick)."""
        self.client.call("estop", reason=reason or f"e-stop by {source}", timeout=2.0)
        self._fault_code = FAULT_CODES["estop"]
        self.fault_detail = reason or f"e-stop by {source}"
        self._emit(Event(time.time(), "fault", source, "E-STOP latched" + (f": {reason}" if reason else "")))
        return {"fault": "estop"}

    def reset_fault(self, *, source: str = "api") -> dict:
        """Clear the latch (refused while a trial runs)."""
        if self._trial is not None:
            raise Conflict("stop the trial before resetting the fault latch")
        try:
            self.client.call("reset", timeout=2.0)
        except CommandError as exc:
            raise Conflict(str(exc)) from exc
        self._fault_code = 0
        self.fault_detail = ""
        self._status["fault_code"] = 0.0
        self._emit(Event(time.time(), "fault", source, "fault latch reset"))
        return {"fault": None}

    @property
    def fault(self) -> str | None:
        code = self._fault_code
        return None if code == 0 else FAULT_NAMES.get(code, f"code {code}")

    # -- status ------------------------------------------------------------------
    def engine_status(self) -> dict[str, float]:
        return self.status_block.read() if self.status_block is not None else {}

    def status(self) -> dict:
        st = self._status or self.engine_status()
        rec = self._recorder
        latest = self.history.last(1)
        lat = np.array(self.gain_latencies) if self.gain_latencies else None
        return {
            "engine_alive": self.engine_alive,
            "fault": self.fault,
            "fault_detail": self.fault_detail or None,
            "controller": self.controller,
            "pilot": self.pilot,
            "plant": self.plant,
            "preset": self.preset if self.plant == "sim" else None,
            "leg": self.active_leg,
            "trial": self.trial,
            "trial_time": st.get("trial_t", 0.0) if self._trial is not None else 0.0,
            "record": self.record,
            "recording": None if rec is None else {"file": str(rec.path), "id": rec.trial_id, **rec.summary()},
            "loop": {
                "rate_set_hz": self.rate,
                "rate_hz": st.get("rate_achieved", 0.0),
                "p50_us": st.get("p50_s", 0.0) * 1e6,
                "p99_us": st.get("p99_s", 0.0) * 1e6,
                "p999_us": st.get("p999_s", 0.0) * 1e6,
                "max_us": st.get("max_s", 0.0) * 1e6,
                "overruns": int(st.get("overruns", 0)),
                "skipped": int(st.get("skipped", 0)),
                "realtime": self.engine_info.get("rt", ""),
                "realtime_detail": self.engine_info.get("rt_detail", ""),
                "heartbeat_age_ms": st.get("heartbeat_age_s", 0.0) * 1e3,
            },
            "gains": self.gains.current.to_dict(),
            "gains_applied": {k: st.get(k, math.nan) for k in ("k_s", "k_d", "alpha", "lam", "learn_gain")},
            "sim": self.sim.current.to_dict() if self.plant == "sim" else None,
            "telemetry": {
                "ring": self.ring.name if self.ring else None,
                "status": self.status_block.name if self.status_block else None,
                "lost": self.reader.lost if self.reader else 0,
                "latest_tick": int(latest["tick"][0]) if len(latest) else None,
            },
            "latency_ms": {
                "slider_to_engine_p50": float(np.percentile(lat, 50) * 1e3) if lat is not None else None,
                "slider_to_engine_p99": float(np.percentile(lat, 99) * 1e3) if lat is not None else None,
                "samples": 0 if lat is None else len(lat),
            },
        }

    # -- recordings --------------------------------------------------------------
    def list_recordings(self) -> list[dict]:
        out = []
        active = self._recorder.trial_id if self._recorder is not None else None
        if self.recordings.is_dir():
            for p in sorted(self.recordings.glob("*.rrd")):
                if p.name.endswith(".salvaged.rrd"):
                    continue
                st = p.stat()
                out.append({"id": p.stem, "file": p.name, "bytes": st.st_size, "modified": st.st_mtime, "active": p.stem == active})
        return out

    def recording_path(self, rec_id: str) -> Path:
        if not re.fullmatch(r"[A-Za-z0-9._-]+", rec_id) or rec_id.startswith("."):
            raise KeyError(rec_id)
        p = self.recordings / f"{rec_id}.rrd"
        if not p.is_file():
            raise KeyError(rec_id)
        return p

    # -- pump --------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        """Every 100 ms, in its own thread: recorder I/O in the pump must not starve the engine's watchdog."""
        while not self._stop.wait(0.1):
            try:
                self.client.send("heartbeat")
            except CommandError:
                pass

    def _pump_loop(self) -> None:
        mono = time.monotonic
        last_flush = mono()
        last_status = 0.0
        lost_seen = 0
        reader = self.reader
        while not self._stop.is_set():
            now = mono()
            recs = reader.poll()
            lost = reader.lost - lost_seen
            lost_seen = reader.lost
            if len(recs):
                self.history.extend(recs)
                self._match_gain_latency(recs)
            rec = self._recorder
            if rec is not None and (len(recs) or lost):
                mine = recs[recs["trial"] == self._rec_trial] if len(recs) else recs
                rec.add(mine, lost_before=lost)
            if rec is not None and now - last_flush >= 0.1:
                try:
                    rec.flush()
                except Exception as exc:
                    self._emit(Event(time.time(), "fault", "recorder", f"recorder error: {exc}"))
                last_flush = now
            if now - last_status >= 0.05:
                self._read_status()
                last_status = now
            self._stop.wait(self.pump_period)

    def _match_gain_latency(self, recs: np.ndarray) -> None:
        pend = self._gain_pending
        if not pend:
            return
        seqs = recs["gain_seq"]
        top = int(seqs[-1])
        while pend and pend[0][0] <= top:
            seq, t_sent = pend.popleft()
            i = int(np.argmax(seqs >= seq))
            t_applied = float(recs["mono"][i])
            self.gain_latencies.append(t_applied - t_sent)
            self.gain_log.append((seq, t_sent, t_applied))

    def _read_status(self) -> None:
        if self.status_block is None:
            return
        st = self.status_block.read()
        self._status = st
        code = int(st.get("fault_code", 0))
        if code != self._fault_code:
            self._fault_code = code
            if code:
                try:
                    info = self.client.call("fault_info", timeout=1.0)
                    self.fault_detail = info.get("detail") or ""
                except CommandError:
                    self.fault_detail = ""
                detail = f" ({self.fault_detail})" if self.fault_detail else ""
                self._emit(Event(time.time(), "fault", "engine", f"fault latched: {self.fault}{detail}", {"code": code, "detail": self.fault_detail}))
            else:  # a reset (announced by reset_fault)
                self.fault_detail = ""

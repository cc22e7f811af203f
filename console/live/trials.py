"""The trial lifecycle: start and stop a trial, its recorder, the operator's choices, the recordings on disk.

A part of :class:`~console.live.runtime.Runtime`; trial start/stop and recorder
changes are serialised by ``Runtime._lock``.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

from backend.params import ParameterError
from backend.telemetry import CommandError
from sim.legs import leg_spec

from .events import Conflict, Event
from .knobs import CONTROLLERS, PILOTS, PREDICTORS, WALKING_PREDICTORS
from .spec import TrialSpec
from .supervision import ENGINE_LOST
from console.recording.space import check_free_space

__all__ = ["TrialLifecycle"]


class TrialLifecycle:
    """Trials, the operator's leg/controller/pilot/record choices, marks and the recordings directory."""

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
        duration: float | None = None,
        source: str = "api",
    ) -> dict:
        """Start a trial; raises Conflict if one is running or a fault is latched, ParameterError on bad names.

        ``leg`` (a leg of the registry, default: the console's) picks the leg; a
        walking leg (two-link, bilateral) walks with the gait pilot at ``speed``
        (m/s, default: the simulation knob ``speed``, which this sets).  ``duration``
        (s, default ``Runtime.expected_trial_s``) is the trial's expected length: a
        recorded trial is refused (Conflict) when the recordings disk has less free
        space than that length needs (:func:`console.recording.space.check_free_space`).
        """
        leg = leg or self.leg
        desc = leg_spec(leg)  # ParameterError names the registered legs
        walking = desc.n_joints > 1
        controller = controller or self.controller
        if walking:
            if pilot not in (None, *desc.pilots):
                raise ParameterError("pilot", pilot, " or ".join(map(repr, desc.pilots)) + f" for the {leg} leg")
            pilot = pilot or desc.pilots[0]
        else:
            pilot = pilot or self.pilot
        if walking:  # the console's default (robust) is a 1-DOF predictor: a walking leg gets its own default
            predictor = predictor or (self.predictor if self.predictor in WALKING_PREDICTORS else WALKING_PREDICTORS[0])
            allowed = WALKING_PREDICTORS
        else:
            predictor = predictor or self.predictor
            allowed = PREDICTORS
        plant = plant or self.plant
        if controller not in CONTROLLERS:
            raise ParameterError("controller", controller, "one of " + ", ".join(map(repr, CONTROLLERS)))
        if not walking:
            self._check_pilot(pilot)
        if walking and plant != "sim":
            raise ParameterError("leg", leg, f"'1dof' with this plant (the {leg} leg is simulated only)")
        if predictor not in allowed:
            raise ParameterError("predictor", predictor, "one of " + ", ".join(map(repr, allowed)) + f" for the {leg} leg")
        if plant != self.plant:
            raise ParameterError("plant", plant, f"{self.plant!r} (the plant this console was started with)")
        with self._lock:
            if self._trial is not None:
                raise Conflict(f"trial {self._trial['id']} is running: stop it first")
            fault = self.fault
            if fault == ENGINE_LOST:
                raise Conflict(f"fault {fault!r} is latched ({self.fault_detail}): restart the engine (POST /api/engine/restart)")
            if fault is not None:
                raise Conflict(f"fault {fault!r} is latched: reset it first")
            if self.record:
                check_free_space(self.recordings, leg=leg, rate=self.rate, duration=self.expected_trial_s if duration is None else duration)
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
                pilot_file=self.pilot_file if pilot == "file" and not walking else None,
            )
            self._trial = {
                "id": trial_id,
                "number": no,
                "controller": controller,
                "pilot": pilot,
                "predictor": predictor,
                "plant": plant,
                "leg": leg,
                "preset": self.preset if plant == "sim" and not walking else None,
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
                    rec.close("trial did not start", timeout=0.8)
                    try:
                        rec.path.unlink()
                    except OSError:
                        pass
                raise Conflict(str(exc)) from exc
            self._trial_no = no
            self.controller, self.predictor = controller, predictor
            if not walking:
                self.pilot = pilot
            walk = f" at {self.sim.current.speed:g} m/s" if walking else ""
            self._emit(Event(time.time(), "trial", source, f"trial {trial_id} started ({controller}, {leg} leg, {pilot} pilot{walk}, {plant})", {"id": trial_id, "leg": leg}))
            return dict(self._trial)

    def _trial_meta(self) -> dict:
        from sim.rig_like import preset as _preset

        meta = dict(self._trial or {})
        meta["gains"] = self.gains.current.to_dict()
        meta["sim"] = self.sim.current.to_dict()
        meta["leg_kind"] = meta.get("leg", "1dof")
        desc = leg_spec(meta["leg_kind"])
        meta["joints"] = list(desc.joints)
        if desc.n_joints > 1:
            from sim.gait import GaitParams

            s = self.sim.current
            meta["leg"] = desc.default_params().replace(k_c=s.k_c, k_b=s.k_b).to_dict()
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
        from console.recording.recorder import TrialRecorder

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
        rec = TrialRecorder(
            path,
            trial_id=stem,
            meta=self._trial_meta(),
            dt=self.dt,
            leg_length=leg_length,
            leg=t.get("leg", "1dof"),
            on_failure=lambda reason, rid=stem: self._on_recording_failed(rid, reason),
        )
        rec.log_initial_gains({**self.gains.current.to_dict(), **self.sim.current.to_dict()}, t=self._latest_t())
        self._rec_trial = t["number"]
        self._recorder = rec
        t["recording"] = stem
        t.setdefault("recordings", []).append(stem)

    def _latest_t(self) -> float:
        last = self.history.last(1)
        return float(last["t"][0]) if len(last) else 0.0

    def _on_recording_failed(self, rid: str, reason: str) -> None:
        """The writer thread could not write recording ``rid`` (disk full, I/O error): say so; control goes on."""
        self._emit(Event(time.time(), "recording_failed", "recorder", f"recording {rid} failed: {reason}; the trial goes on unrecorded", {"id": rid, "reason": reason}))

    def stop_trial(self, *, source: str = "api") -> dict:
        """Stop the running trial; the recording is completed and closed (within ~1 s whatever the disk does).

        Conflict if none runs.  ``source`` is also the trial's ``stop_reason``
        (``"engine_lost"`` when the supervisor stops it).
        """
        with self._lock:
            if self._trial is None:
                raise Conflict("no trial is running")
            reply: dict = {"ticks": None}
            if self._engine_lost is None:
                try:
                    reply = self.client.call("stop_trial", timeout=2.0)
                except CommandError as exc:
                    reply = {"ticks": None, "error": str(exc)}
            ticks = reply.get("ticks")
            rec_summary = None
            if self._recorder is not None:
                # let the pump drain the ring up to the engine's last tick (bounded: Stop answers within ~1 s)
                deadline = time.monotonic() + 0.3
                end = self.ring.written if self.ring is not None else 0
                while time.monotonic() < deadline:
                    last = self._recorder.last_tick
                    if (ticks and last is not None and last >= ticks - 1) or (not ticks and self.pumped >= end):
                        break
                    time.sleep(0.005)
                rec, self._recorder = self._recorder, None
                rec_summary = rec.close(f"stopped by {source}", timeout=0.6)
            if ticks is None:  # the engine did not answer: the last tick of this trial that reached the console
                last = self.history.last(1)
                if len(last) and int(last["trial"][0]) == self._trial["number"]:
                    ticks = int(last["tick"][0]) + 1
            trial = dict(self._trial)
            trial.update(stopped=time.time(), ticks=ticks, stop_reason=source, recording_summary=rec_summary)
            self._last_trial = trial
            self._trial = None
            self._emit(Event(time.time(), "trial", source, f"trial {trial['id']} stopped ({source}) after {ticks} ticks", {"id": trial["id"], "summary": rec_summary, "reason": source}))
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
        if leg_spec(leg).n_joints > 1 and self.plant != "sim":
            raise ParameterError("leg", leg, f"'1dof' with this plant (the {leg} leg is simulated only)")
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

    @property
    def pilots(self) -> tuple[str, ...]:
        """The 1-DOF pilots this console can play (``file`` only with ``--pilot-file``)."""
        return PILOTS if self.pilot_file else tuple(p for p in PILOTS if p != "file")

    def _check_pilot(self, pilot: str) -> None:
        """ParameterError for a name no console knows; Conflict for ``file`` on a console without a file (409)."""
        if pilot == "file" and not self.pilot_file:
            raise Conflict("pilot 'file' needs a console started with `mipexo serve --pilot-file PATH`")
        if pilot not in self.pilots:
            raise ParameterError("pilot", pilot, "one of " + ", ".join(map(repr, self.pilots)))

    def set_pilot(self, pilot: str, *, source: str = "api") -> None:
        self._check_pilot(pilot)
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
                    rec.close(f"recording switched off by {source}", timeout=0.8)
                    self._trial["recording"] = None
            self._emit(Event(time.time(), "record", source, "recording on" if on else "recording off"))

    def mark(self, note: str, *, source: str = "api") -> Event:
        """A note into the recording (and to every client)."""
        note = (note or "").strip() or "mark"
        ev = Event(time.time(), "mark", source, note[:500], {"t": self._latest_t()})
        self._emit(ev)
        return ev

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

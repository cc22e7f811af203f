"""The console-side runtime: one object that the API and the view talk to.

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
import math
import multiprocessing as mp
import os
import threading
from pathlib import Path

import numpy as np

from backend.gains import GainStore
from backend.params import ParameterError
from backend.realtime import RATE_MAX, RATE_MIN
from backend.telemetry import CommandClient, SampleRing, StatusBlock, sample_dtype
from sim.legs import leg_spec

from .events import Conflict, Event, EventLog
from .history import History
from .knobs import (
    CONTROLLERS,
    PILOTS,
    PREDICTORS,
    TWO_LINK_MODEL_ERROR,
    KnobSync,
    LiveStore,
    SimKnobs,
)
from .link import EngineLink
from .supervision import EngineSupervision
from .spec import LEGS, RING_JOINTS
from .trials import TrialLifecycle

__all__ = ["Runtime", "LiveStore", "Event", "Conflict", "SimKnobs", "CONTROLLERS", "PILOTS", "PREDICTORS", "LEGS", "TWO_LINK_MODEL_ERROR"]


class Runtime(EngineLink, EngineSupervision, TrialLifecycle, KnobSync, EventLog):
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
        leg: the default leg of trials, a leg of the registry: "1dof", "two-link", "bilateral" (a trial may ask for another).
        expected_trial_s: expected length of a trial that does not give its ``duration`` (s): a
            recorded trial is refused at start when the recordings disk cannot hold that much.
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
        expected_trial_s: float = 120.0,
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
        self.expected_trial_s = float(expected_trial_s)
        self.heartbeat_timeout = heartbeat_timeout
        self.pump_period = pump_period
        self.orphan_grace = orphan_grace
        self.gains = GainStore()
        self.leg = leg
        self.sim = LiveStore(SimKnobs(model_error=leg_spec(leg).model_error) if leg_spec(leg).n_joints > 1 else SimKnobs())
        self.controller = "mip"
        self.pilot = "sine"
        self.predictor = "ilc"
        self._init_events()
        self.sample_dtype = sample_dtype(RING_JOINTS)
        """The ring record: per-joint columns for every leg of the registry (backend.telemetry.sample_dtype)."""
        self.history = History(int(history_s * self.rate), self.sample_dtype)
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
        self._sup_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self.pumped = 0
        """Ring position the pump has read up to."""
        self._proc: mp.process.BaseProcess | None = None
        self.client: CommandClient | None = None
        self.ring: SampleRing | None = None
        self.status_block: StatusBlock | None = None
        self.reader = None
        self.engine_info: dict = {}
        self.started = False
        self.gains.subscribe(self._on_gains)
        self.sim.subscribe(self._on_sim)

    # -- status ------------------------------------------------------------------
    def engine_status(self) -> dict[str, float]:
        """The engine's status block (its last values, also after it is gone)."""
        sb = self.status_block
        return sb.read() if sb is not None else {}

    def status(self) -> dict:
        """Everything an operator's screen shows.  While the engine is gone (``fault: "engine_lost"``)
        the fields it owns (``loop``, ``gains_applied``, ``trial_time``, ``can``) are its last values, listed in ``stale``."""
        st = self._status or self.engine_status()
        lost = self._engine_lost
        rec = self._recorder
        latest = self.history.last(1)
        lat = np.array(self.gain_latencies) if self.gain_latencies else None
        return {
            "engine_alive": self.engine_alive and lost is None,
            "engine_pid": self.engine_pid,
            "engine": {"pid": self.engine_pid, "lost": lost, "restarts": self.engine_restarts},
            "stale": (["loop", "gains_applied", "trial_time"] + (["can"] if self.plant == "can" else [])) if lost is not None else [],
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
                "rate_hz": 0.0 if lost is not None else st.get("rate_achieved", 0.0),
                "stale": lost is not None,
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
            "can": None if self.plant != "can" else {
                "rejected": {
                    "host": {k: int(st.get(f"can_rej_{k}", 0)) for k in ("auth", "replay", "stale", "malformed")},
                    "rig": {k: int(st.get(f"can_rig_rej_{k}", 0)) for k in ("auth", "replay", "malformed")},
                }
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

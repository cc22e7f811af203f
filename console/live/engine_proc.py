"""The engine process: one Engine on a real-time clock, fed by commands, publishing to the ring.

Started by :class:`console.live.runtime.Runtime` with ``multiprocessing`` (spawn).
It runs any leg of the registry (``sim.legs``: the 1-DOF knee, the two-link
HUALEX leg, both legs), built by ``sim.scenarios.build_engine`` and chosen per
trial (``TrialSpec.leg``).
Threads:

* the **control thread** (the process's main thread) waits for each absolute
  deadline, applies queued actions (one ``deque.popleft`` each), checks the
  console heartbeat, ticks the engine and publishes one record per tick into
  the shared-memory ring.  It never blocks on the console.
* the **command threads** (:class:`backend.telemetry.CommandServer`): one
  receives from the pipe and takes heartbeats itself, a worker handles the
  requests in order (so a slow one never delays a heartbeat), does anything
  slow (building a plant and controller, starting a CAN bus) itself and hands
  the result to the control thread as an action; it replies once the control
  thread has run it.

The per-cycle learning of the predictor runs in a one-worker thread pool
(``learn_async``), never in the control thread.  No logging, disk or UI here.

If the console's heartbeat stops (or its pipe closes) the engine trips the
``heartbeat_lost`` fault: zero torque, latched.  When the console process is
gone for good the engine stays safe for ``orphan_grace`` seconds, so its last
state can still be read from shared memory, then stops the plant and exits.
"""

from __future__ import annotations

import collections
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

from backend.engine import Engine
from backend.gains import GainStore
from backend.heartbeat import Heartbeat
from backend.params import ParameterError
from backend.realtime import RealtimeClock, try_realtime
from backend.safety import Safety
from backend.telemetry import (
    MODE_CODES,
    CommandServer,
    SampleRing,
    StatusBlock,
    sample_dtype,
)

from ._build import build_trial
from .spec import ACCEL_CUTOFF_HZ, LEGS, EngineConfig, TrialSpec

__all__ = ["EngineConfig", "TrialSpec", "main", "ACCEL_CUTOFF_HZ", "LEGS"]


class EngineHost:
    """State of the engine process; the control loop is :meth:`run`."""

    def __init__(self, cfg: EngineConfig, rx, tx) -> None:
        self.cfg = cfg
        self.ring_joints = tuple(cfg.joints)
        self.ring = SampleRing(name=cfg.ring_name, create=False, untrack=False, dtype=sample_dtype(self.ring_joints))
        self.status = StatusBlock(name=cfg.status_name, create=False, untrack=False)
        self.clock = RealtimeClock(cfg.rate, spin=cfg.spin)
        self.dt = self.clock.period
        self.heartbeat = Heartbeat(cfg.heartbeat_timeout)
        self.store = GainStore()
        self.safety = Safety()
        self.engine: Engine | None = None
        self.trial = 0
        self.gain_seq = 0
        self.mode = "mip"
        self.mode_code = MODE_CODES["mip"]
        self.actions: collections.deque = collections.deque()
        self.running = True
        self.rt = None
        self._rate_est = 0.0
        # The learning worker keeps the control thread's SCHED_FIFO on purpose: it holds
        # the GIL in numpy calls, and a SCHED_OTHER worker preempted while holding it
        # makes the control thread wait (priority inversion; measured: 991 Hz, p99 0.95 ms,
        # 533 overruns in 30 s, against 1000 Hz, p99 ~50 us).
        self.learn_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="learn")
        self.parent = os.getppid()
        self.server = CommandServer(rx, tx, self.handle, on_heartbeat=self.heartbeat.beat, on_closed=self.heartbeat.cut)

    # -- command thread ------------------------------------------------------
    def _in_loop(self, fn: Callable[[], Any], timeout: float = 2.0) -> Any:
        """Run ``fn`` in the control thread between ticks; wait for it."""
        done = threading.Event()
        box: list = []

        def action() -> None:
            try:
                box.append((True, fn()))
            except Exception as exc:  # reported to the caller
                box.append((False, exc))
            try:  # the caller reads the status block next: make it current first
                self._publish_status(time.monotonic())
            except Exception:
                pass
            done.set()

        self.actions.append(action)
        if not done.wait(timeout):
            raise RuntimeError("control thread did not run the command in time")
        ok, value = box[0]
        if not ok:
            raise value
        return value

    def handle(self, msg: dict) -> dict | None:
        kind = msg["kind"]
        fn = getattr(self, "cmd_" + kind, None)
        if fn is None:
            raise ValueError(f"unknown command {kind!r}")
        return fn(msg)

    def cmd_ping(self, msg: dict) -> dict:
        return {"pid": os.getpid(), "rt": self.rt.policy if self.rt else "", "rt_detail": self.rt.detail if self.rt else ""}

    def cmd_gains(self, msg: dict) -> dict:
        values = dict(msg["values"])
        seq = int(msg.get("seq", 0))
        self.store.current.replace(**values)  # validate here (raises ParameterError) ...

        def apply() -> None:  # ... publish in the control thread, with its sequence number
            self.store.update(msg.get("source", "console"), **values)
            self.gain_seq = seq

        self._in_loop(apply)
        return {"gain_seq": seq}

    def cmd_set_mode(self, msg: dict) -> dict:
        mode = msg["mode"]
        if mode not in MODE_CODES:
            raise ParameterError("controller", mode, "one of 'mip', 'sac'")

        def apply() -> None:
            self.mode, self.mode_code = mode, MODE_CODES[mode]
            if self.engine is not None:
                self.engine.controller.set_mode(mode)

        self._in_loop(apply)
        return {"mode": mode}

    def cmd_sim(self, msg: dict) -> dict:
        """Live simulation knobs: k_c, k_b (plant coupling), amplitude, omega (sine pilot), speed (gait pilot)."""
        values = dict(msg["values"])
        eng = self.engine
        speed = values.get("speed")
        pilot = getattr(getattr(eng, "plant", None), "pilot", None) if eng is not None else None
        walking = pilot is not None and hasattr(pilot, "set_speed")
        if speed is not None and walking and hasattr(pilot, "_table"):
            # the pattern of a new speed is an FFT + table (~3 ms): build it here, in the
            # command thread, so that set_speed in the control thread only looks it up (~0.2 ms)
            pilot._table(float(speed))

        def apply() -> dict:
            eng = self.engine
            if eng is None:
                return {"applied": []}
            plant = eng.plant
            applied = []
            if not hasattr(plant, "leg"):
                raise ValueError("simulation parameters need the simulated plant")
            coupling = {k: values[k] for k in ("k_c", "k_b") if k in values}
            if coupling:
                plant.leg = plant.leg.replace(**coupling)
                applied += list(coupling)
            pil = {k: values[k] for k in ("amplitude", "omega") if k in values}
            if pil and hasattr(plant.pilot, "set"):
                plant.pilot.set(plant.truth.t, **pil)
                applied += list(pil)
            if speed is not None and hasattr(plant.pilot, "set_speed"):
                plant.pilot.set_speed(float(speed), plant.truth.t)
                applied.append("speed")
            return {"applied": applied}

        return self._in_loop(apply)

    def cmd_start_trial(self, msg: dict) -> dict:
        spec: TrialSpec = msg["spec"]
        if self.engine is not None:
            raise RuntimeError(f"trial {self.trial} is running: stop it first")
        if self.safety.fault is not None:
            raise RuntimeError(f"fault {self.safety.fault!r} is latched: reset first")
        if spec.gains:
            self.store.current.replace(**spec.gains)
        engine = build_trial(self, spec)
        trial = int(msg.get("trial", self.trial + 1))
        engine.start()  # may raise PlantFault (a rig that does not answer)

        def swap() -> float:
            if spec.gains:
                self.store.update("trial", **spec.gains)
                self.gain_seq = spec.gain_seq
            self.trial = trial
            self.mode, self.mode_code = spec.controller, MODE_CODES[spec.controller]
            self.clock.stats.reset()
            self.clock.overruns = self.clock.skipped = 0
            self.engine = engine
            return time.monotonic()

        t0 = self._in_loop(swap)
        return {"trial": trial, "mono": t0, "dt": self.dt}

    def cmd_stop_trial(self, msg: dict) -> dict:
        def stop() -> dict:
            eng = self.engine
            if eng is None:
                return {"ticks": 0, "trial": self.trial, "was_running": False}
            self.engine = None
            try:
                eng.stop()
            except Exception:
                pass
            return {
                "ticks": eng.ticks,
                "trial": self.trial,
                "was_running": True,
                "exceptions": eng.exceptions,
                "last_error": eng.last_error,
                "ring_written": self.ring.written,
            }

        return self._in_loop(stop)

    def cmd_estop(self, msg: dict) -> dict:
        self.safety.estop()  # flag: latches on the next check even before the action runs
        self._in_loop(lambda: self.safety.trip("estop", msg.get("reason") or "operator e-stop"))
        return {"fault": self.safety.fault}

    def cmd_reset(self, msg: dict) -> dict:
        def reset() -> None:
            if self.engine is not None:
                raise RuntimeError("stop the trial before resetting the fault latch")
            if self.heartbeat.expired(time.monotonic()):
                raise RuntimeError("console heartbeat is not alive")
            self.safety.reset()

        self._in_loop(reset)
        return {"fault": None}

    def cmd_fault_info(self, msg: dict) -> dict:
        return {"fault": self.safety.fault, "detail": self.safety.fault_detail}

    def cmd_stats(self, msg: dict) -> dict:
        c = self.clock
        return {
            "hist": c.stats.hist.copy(),
            "count": c.stats.count,
            "max_s": c.stats.max_s,
            "overruns": c.overruns,
            "skipped": c.skipped,
            "rate_achieved": c.achieved_rate,
            "rt": self.rt.policy if self.rt else "",
            "rt_detail": self.rt.detail if self.rt else "",
            "learn_seconds": list(getattr(self.engine.predictor, "learn_seconds", [])) if self.engine else [],
        }

    def cmd_shutdown(self, msg: dict) -> dict:
        def stop() -> None:
            self.running = False

        self._in_loop(stop)
        return {}

    # -- control thread --------------------------------------------------------
    def _publish_status(self, now: float) -> None:
        c = self.clock
        st = c.stats
        eng = self.engine
        g = self.store.current
        self.status.write(
            {
                "pid": os.getpid(),
                "mono": now,
                "alive": 1.0,
                "rate_set": c.rate,
                "rate_achieved": self._rate_est,
                "p50_s": st.percentile(50) if st.count else 0.0,
                "p99_s": st.percentile(99) if st.count else 0.0,
                "p999_s": st.percentile(99.9) if st.count else 0.0,
                "max_s": st.max_s,
                "overruns": c.overruns,
                "skipped": c.skipped,
                "loop_ticks": c.ticks,
                "rt_fifo": 1.0 if (self.rt and self.rt.policy == "SCHED_FIFO") else 0.0,
                "trial_active": 1.0 if eng is not None else 0.0,
                "trial": self.trial,
                "trial_ticks": eng.ticks if eng is not None else 0,
                "trial_t": eng.t if eng is not None else 0.0,
                "fault_code": self.safety.fault_code,
                "mode": self.mode_code,
                "gain_seq": self.gain_seq,
                "k_s": g.k_s,
                "k_d": g.k_d,
                "alpha": g.alpha,
                "lam": g.lam,
                "learn_gain": g.learn_gain,
                "heartbeat_age_s": self.heartbeat.age(now),
                "saturated_ticks": self.safety.saturated_ticks,
                "exceptions": eng.exceptions if eng is not None else 0,
                "console_alive": 0.0 if self.heartbeat.is_cut else 1.0,
            }
        )
        rej = getattr(eng.plant, "rejects_by_kind", None) if eng is not None else None
        if rej is not None:  # the CAN plant: rejected frames by kind, per side
            r = rej()
            self.status.write({f"can_rej_{k}": float(v) for k, v in r["host"].items()} | {f"can_rig_rej_{k}": float(v) for k, v in r["rig"].items()})

    def run(self) -> None:
        self.rt = try_realtime(self.cfg.rt_priority)
        self.server.start()
        clock = self.clock
        actions = self.actions
        hb = self.heartbeat
        safety = self.safety
        mono = time.monotonic
        every = self.cfg.status_every
        self._rate_est = 0.0
        rate_t0, rate_n0 = mono(), 0
        # the watchdog's window opens with the loop: the seconds a loaded host takes to start this
        # process are not the console's silence (its heartbeats wait in the pipe meanwhile)
        hb.beat()
        clock.start()
        n = 0
        while self.running:
            clock.wait()
            while actions:
                actions.popleft()()
            now = mono()
            if hb.expired(now) and safety.fault is None:
                safety.trip("heartbeat_lost", hb.reason(now))
            eng = self.engine
            if eng is not None:
                eng.tick()
            n += 1
            if n % every == 0:
                if now - rate_t0 >= 1.0:
                    self._rate_est = (clock.ticks - rate_n0) / (now - rate_t0)
                    rate_t0, rate_n0 = now, clock.ticks
                self._publish_status(now)
                if hb.is_cut and hb.since_cut(now) > self.cfg.orphan_grace:
                    break
                if os.getppid() != self.parent:
                    hb.cut("console process exited")
            clock.done()
        self._shutdown()

    def _shutdown(self) -> None:
        eng, self.engine = self.engine, None
        if eng is not None:
            try:
                eng.stop()
            except Exception:
                pass
        try:
            self._publish_status(time.monotonic())
            self.status.write({"alive": 0.0})
        except Exception:
            pass
        self.learn_pool.shutdown(wait=False, cancel_futures=True)


def main(cfg: EngineConfig, rx, tx) -> None:
    """Entry point of the engine process (``multiprocessing.Process(target=main, ...)``)."""
    import signal

    sys.setswitchinterval(5e-5)  # the learning thread must not hold the GIL across a deadline
    host = EngineHost(cfg, rx, tx)
    # Ctrl-C in a terminal reaches the whole process group: the console decides when the engine stops
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def _term(signum, frame) -> None:
        host.running = False

    signal.signal(signal.SIGTERM, _term)
    try:
        host.run()
    finally:
        host.ring.close()
        host.status.close()

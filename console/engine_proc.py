"""The engine process: one Engine on a real-time clock, fed by commands, publishing to the ring.

Started by :class:`console.runtime.Runtime` with ``multiprocessing`` (spawn).
It runs the 1-DOF leg (``sim.scenarios.build_engine``) or the two-link HUALEX
leg (``sim.two_link.build_two_link_engine``), chosen per trial (``TrialSpec.leg``).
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
import gc
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable

from backend.engine import Engine
from backend.gains import GainStore
from backend.heartbeat import Heartbeat
from backend.params import ParameterError
from backend.plant import create_plant
from backend.realtime import RealtimeClock, try_realtime
from backend.safety import Safety
from backend.telemetry import MODE_CODES, ONE_DOF_TAIL, CommandServer, SampleRing, StatusBlock
from backend.types import Command, PlantState, Prediction

__all__ = ["EngineConfig", "TrialSpec", "main", "ACCEL_CUTOFF_HZ", "LEGS"]

ACCEL_CUTOFF_HZ = 50.0
"""Low-pass on the measured acceleration of eq. 7 in live trials (a rig filters it; see sim/rig_like.py)."""

LEGS = ("1dof", "two-link")
"""Legs the engine can run: the 1-DOF knee (sim.scenarios) and the HUALEX two-link leg (sim.two_link)."""


def _settle_heap() -> None:
    """Collect now and freeze what survives, so no full collection of the trial's
    long-lived objects lands on a deadline (a full GC pause measured 11-15 ms here)."""
    gc.collect()
    gc.freeze()


@dataclass(frozen=True)
class EngineConfig:
    """Everything the engine process needs at start (picklable)."""

    ring_name: str
    status_name: str
    rate: float = 1000.0
    heartbeat_timeout: float = 0.5
    orphan_grace: float = 3.0
    rt_priority: int = 50
    spin: float = 0.0
    status_every: int = 50


@dataclass(frozen=True)
class TrialSpec:
    """One trial as the console asks for it (picklable)."""

    controller: str = "mip"
    predictor: str = "ilc"
    pilot: str = "sine"
    plant: str = "sim"
    plant_kwargs: dict = field(default_factory=dict)
    preset: str = "rig_like"
    sim: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    gain_seq: int = 0
    leg: str = "1dof"
    """"1dof" or "two-link" (the HUALEX leg walking with the gait pilot, sim.two_link)."""


class _Sink:
    """Engine sink: one ring record per tick (ground truth of a simulated plant where it has one)."""

    __slots__ = ("ring", "host", "truth_of", "mono")

    def __init__(self, ring: SampleRing, host: "EngineHost", plant) -> None:
        self.ring = ring
        self.host = host
        self.truth_of = plant if hasattr(plant, "truth") else None
        self.mono = time.monotonic

    def __call__(self, state: PlantState, pred: Prediction, cmd: Command, fault: int) -> None:
        h = self.host
        tr = self.truth_of.truth if self.truth_of is not None else state
        self.ring.publish(
            (
                h.engine.ticks,
                self.mono(),
                state.t,
                tr.theta_h,
                tr.dtheta_h,
                tr.theta,
                tr.dtheta,
                pred.theta_hat,
                pred.dtheta_hat,
                tr.tau_h,
                cmd.tau_hat_h,
                cmd.tau_c,
                cmd.tau,
                pred.phi,
                pred.authority,
                state.gait_event,
                fault,
                h.gain_seq,
                h.mode_code,
                h.trial,
                h.clock.last_err,
            )
            + ONE_DOF_TAIL
        )


class _TwoLinkSink:
    """Engine sink of the two-link leg: the hip in the scalar columns, both joints in the per-joint ones.

    Per tick: a few ``tolist()`` calls and one tuple (~12 µs with the ring store); the pilot's gait
    phase is one bisect + a few multiplications.
    """

    __slots__ = ("ring", "host", "truth_of", "pilot", "mono")

    def __init__(self, ring: SampleRing, host: "EngineHost", plant) -> None:
        self.ring = ring
        self.host = host
        self.truth_of = plant if hasattr(plant, "truth") else None
        self.pilot = getattr(plant, "pilot", None) if hasattr(getattr(plant, "pilot", None), "phase") else None
        self.mono = time.monotonic

    def __call__(self, state: PlantState, pred: Prediction, cmd: Command, fault: int) -> None:
        h = self.host
        tr = self.truth_of.truth if self.truth_of is not None else state
        th_h, th, th_hat, tau_h = _pair(tr.theta_h), _pair(tr.theta), _pair(pred.theta_hat), _pair(tr.tau_h)
        tau_hat, tau_c, tau, auth = _pair(cmd.tau_hat_h), _pair(cmd.tau_c), _pair(cmd.tau), _pair(pred.authority)
        pil = self.pilot
        if pil is not None:
            gait_phase = pil.phase(state.t) % _TWO_PI
            speed = pil.speed
        else:
            gait_phase = speed = _NAN
        stance = 1.0 if (tr.stance if hasattr(tr, "stance") else state.stance) else 0.0
        dth_h, dth, dth_hat = _pair(tr.dtheta_h), _pair(tr.dtheta), _pair(pred.dtheta_hat)
        self.ring.publish(
            (
                h.engine.ticks,
                self.mono(),
                state.t,
                th_h[0],
                dth_h[0],
                th[0],
                dth[0],
                th_hat[0],
                dth_hat[0],
                tau_h[0],
                tau_hat[0],
                tau_c[0],
                tau[0],
                pred.phi,
                auth[0],
                state.gait_event,
                fault,
                h.gain_seq,
                h.mode_code,
                h.trial,
                h.clock.last_err,
                th_h[0], th[0], th_hat[0], tau_h[0], tau_hat[0], tau_c[0], tau[0], auth[0],
                th_h[1], th[1], th_hat[1], tau_h[1], tau_hat[1], tau_c[1], tau[1], auth[1],
                gait_phase,
                stance,
                speed,
                2,
                0,
            )
        )


_NAN = float("nan")
_TWO_PI = 2.0 * 3.141592653589793


def _pair(v) -> tuple[float, float]:
    """(hip, knee) floats of a per-joint value (an array of shape (2,), or a scalar for both)."""
    if isinstance(v, (int, float)):
        return (float(v), float(v))
    a = v.tolist()
    return (a[0], a[1])


class EngineHost:
    """State of the engine process; the control loop is :meth:`run`."""

    def __init__(self, cfg: EngineConfig, rx, tx) -> None:
        self.cfg = cfg
        self.ring = SampleRing(name=cfg.ring_name, create=False, untrack=False)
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
        engine = self._build(spec)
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

    def _build(self, spec: TrialSpec) -> Engine:
        if spec.leg == "two-link":
            return self._build_two_link(spec)
        if spec.leg != "1dof":
            raise ParameterError("leg", spec.leg, "one of " + ", ".join(map(repr, LEGS)))
        from backend.control import AccelParams
        from sim.pilots import MultiPilot
        from sim.rig_like import LivePilot, SimLive, preset
        from sim.scenarios import build_engine

        sim = SimLive.from_dict({k: v for k, v in spec.sim.items() if k in SimLive.__dataclass_fields__}) if spec.sim else SimLive()
        leg, sensors = preset(spec.preset)
        leg = leg.replace(k_c=sim.k_c, k_b=sim.k_b)
        if spec.plant == "sim":
            if spec.pilot == "sine":
                pilot = LivePilot(sim.amplitude, sim.omega)
            elif spec.pilot == "multi":
                pilot = MultiPilot()
            else:
                raise ParameterError("pilot", spec.pilot, "one of 'sine', 'multi'")
            plant = create_plant("sim", pilot=pilot, leg=leg, sensors=sensors, dt=self.dt, **spec.plant_kwargs)
        else:
            plant = create_plant(spec.plant, **{"dt": self.dt, **spec.plant_kwargs})
        engine = build_engine(
            controller=spec.controller,
            predictor=spec.predictor,
            accel=AccelParams(source="measured", cutoff_hz=ACCEL_CUTOFF_HZ),
            leg=leg,
            model_error=sim.model_error,
            gains=self.store,
            dt=self.dt,
            plant=plant,
            learn_async=self.learn_pool.submit,
        )
        engine.safety = self.safety  # one latch across trials
        engine.sink = _Sink(self.ring, self, plant)
        self._warm_up(spec, leg, sensors)
        return engine

    def _build_two_link(self, spec: TrialSpec) -> Engine:
        """The HUALEX leg walking with the gait pilot (docs/HUALEX.md's simulation: uniform rods, ideal sensors)."""
        from sim.gait import GaitParams, GaitPilot
        from sim.two_link import build_two_link_engine, two_link_dmp_params, two_link_predictor_params

        if spec.plant != "sim":
            raise ParameterError("plant", spec.plant, "'sim' for the two-link leg (no two-link rig plant yet)")
        if spec.pilot != "gait":
            raise ParameterError("pilot", spec.pilot, "'gait' for the two-link leg")
        sim = dict(spec.sim)
        speed = float(sim.get("speed", 1.0))
        model_error = float(sim.get("model_error", 0.2))

        def make(pilot, learn_async=None):
            eng = build_two_link_engine(
                controller=spec.controller,
                pilot=pilot,
                model_error=model_error,
                gains=self.store if learn_async is not None else None,
                predictor=two_link_predictor_params(mode=spec.predictor),
                dmp=two_link_dmp_params(features="paper" if spec.predictor == "paper" else "zu"),
                dt=self.dt,
            )
            leg = eng.plant.leg.replace(k_c=float(sim.get("k_c", eng.plant.leg.k_c)), k_b=float(sim.get("k_b", eng.plant.leg.k_b)))
            eng.plant.leg = leg
            if learn_async is not None:
                for j in eng.predictor.joints:  # per-joint learning off the control thread
                    j.learn_async = learn_async
            return eng

        engine = make(GaitPilot(GaitParams(speed=speed)), self.learn_pool.submit)
        engine.safety = self.safety  # one latch across trials
        engine.sink = _TwoLinkSink(self.ring, self, engine.plant)
        try:  # warm-up: past the first learned gait cycle, offline (see _warm_up)
            warm = make(GaitPilot(GaitParams(speed=speed)))
            warm.start()
            warm.run_lockstep(int(1.2 * warm.plant.pilot.period() / self.dt) + 50)
            warm.stop()
        except Exception:
            pass
        _settle_heap()
        return engine

    def _warm_up(self, spec: TrialSpec, leg, sensors) -> None:
        """Run the same controller and predictor offline (lockstep, simulated leg) past the first gait cycle.

        The first per-cycle learning of a fresh process is ~10x slower than the
        next ones (first calls into numpy's FFT and linear algebra); doing it
        here, in the command thread before the trial's first tick, keeps it off
        the live trial's deadlines.  Never raises.
        """
        from backend.control import AccelParams
        from sim.scenarios import build_engine

        try:
            warm = build_engine(
                controller=spec.controller,
                predictor=spec.predictor,
                accel=AccelParams(source="measured", cutoff_hz=ACCEL_CUTOFF_HZ),
                leg=leg,
                sensors=sensors,
                dt=self.dt,
            )
            warm.start()
            warm.run_lockstep(int(2.2 / self.dt))
            warm.stop()
        except Exception:
            pass
        _settle_heap()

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

"""Build one trial's engine in the engine process (command thread): plant, predictor, controller, sink, warm-up."""

from __future__ import annotations

import gc

from backend.engine import Engine
from backend.params import ParameterError
from backend.plant import create_plant

from ._sinks import RingSink
from .spec import ACCEL_CUTOFF_HZ, TrialSpec

__all__ = ["build_trial", "settle_heap"]


def settle_heap() -> None:
    """Collect now and freeze what survives, so no full collection of the trial's
    long-lived objects lands on a deadline (a full GC pause measured 11-15 ms here)."""
    gc.collect()
    gc.freeze()


def build_trial(host, spec: TrialSpec) -> Engine:
    """The engine of one trial for ``host`` (an :class:`~console.live.engine_proc.EngineHost`), warmed up."""
    from sim.legs import LEG_NAMES, leg_spec

    leg_desc = leg_spec(spec.leg)  # ParameterError names the registered legs
    if leg_desc.n_joints > 1:
        return _build_walking(host, spec, leg_desc, LEG_NAMES.index(spec.leg))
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
        plant = create_plant("sim", pilot=pilot, leg=leg, sensors=sensors, dt=host.dt, **spec.plant_kwargs)
    else:
        extra = {}
        if spec.plant == "can":  # the rig must be the leg the controller models: the session refuses another
            from sim.rig_emulator import leg_identity

            extra["expect_leg"] = leg_identity(leg, sensors, preset=spec.preset)
        plant = create_plant(spec.plant, **{"dt": host.dt, **extra, **spec.plant_kwargs})
    engine = build_engine(
        controller=spec.controller,
        predictor=spec.predictor,
        accel=AccelParams(source="measured", cutoff_hz=ACCEL_CUTOFF_HZ),
        leg=leg,
        model_error=sim.model_error,
        gains=host.store,
        dt=host.dt,
        plant=plant,
        learn_async=host.learn_pool.submit,
    )
    engine.safety = host.safety  # one latch across trials
    engine.sink = RingSink(host.ring, host, plant, joints=leg_desc.joints, ring_joints=host.ring_joints, leg=LEG_NAMES.index(spec.leg))
    _warm_up(host, spec, leg, sensors)
    return engine

def _build_walking(host, spec: TrialSpec, leg_desc, code: int) -> Engine:
    """A walking leg (two-link, bilateral) with the gait pilot (docs/HUALEX.md's simulation: uniform rods, ideal sensors)."""
    from sim.scenarios import build_engine

    if spec.plant != "sim":
        raise ParameterError("plant", spec.plant, f"'sim' for the {spec.leg} leg (no walking rig plant yet)")
    if spec.pilot not in leg_desc.pilots:
        raise ParameterError("pilot", spec.pilot, f"one of {', '.join(map(repr, leg_desc.pilots))} for the {spec.leg} leg")
    sim = dict(spec.sim)
    speed = float(sim.get("speed", 1.0))
    model_error = float(sim.get("model_error", leg_desc.model_error))

    def make(learn_async=None):
        eng = build_engine(
            leg=spec.leg,
            controller=spec.controller,
            pilot=leg_desc.make_pilot(spec.pilot, speed=speed),
            model_error=model_error,
            gains=host.store if learn_async is not None else None,
            predictor=spec.predictor,
            dt=host.dt,
            learn_async=learn_async,
        )
        leg = eng.plant.leg
        eng.plant.leg = leg.replace(k_c=float(sim.get("k_c", leg.k_c)), k_b=float(sim.get("k_b", leg.k_b)))
        return eng

    engine = make(host.learn_pool.submit)
    engine.safety = host.safety  # one latch across trials
    engine.sink = RingSink(host.ring, host, engine.plant, joints=leg_desc.joints, ring_joints=host.ring_joints, leg=code)
    try:  # warm-up: past the first learned gait cycle, offline (see _warm_up)
        warm = make()
        warm.start()
        warm.run_lockstep(int(1.2 * warm.plant.pilot.period() / host.dt) + 50)
        warm.stop()
    except Exception:
        pass
    settle_heap()
    return engine


def _warm_up(host, spec: TrialSpec, leg, sensors) -> None:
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
            dt=host.dt,
        )
        warm.start()
        warm.run_lockstep(int(2.2 / host.dt))
        warm.stop()
    except Exception:
        pass
    settle_heap()

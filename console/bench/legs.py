"""Whole-tick cost of every leg of the registry: plant + predictor + SAC/MIP + safety (``Engine.tick``, offline, no sink)."""

from __future__ import annotations

import statistics
import time

__all__ = ["leg_ticks", "LEG_TICK_GOALS_US", "STAGES"]

LEG_TICK_GOALS_US = {"1dof": 15.0, "two-link": 20.0, "bilateral": 40.0}
"""Median goals of issue 11 (µs per tick, MIP)."""

STAGES = ("plant_read", "predictor", "controller", "safety", "plant_write")
"""The stages of ``Engine.tick`` timed one by one in ``parts`` (in tick order)."""


def leg_ticks(*, repeat: int = 3, ticks: int = 3000, warm: int = 2500) -> dict:
    """Per leg and controller: the best median over ``repeat`` runs of ``ticks`` ticks after ``warm`` ticks (µs).

    The warm-up passes the first learned gait cycles, so the median is the
    steady tick; the learning itself runs at a gait event and shows in the p99.
    Each entry's ``parts`` is the median of every stage of the tick (:data:`STAGES`),
    timed in a separate run with a clock around each call (~0.1 µs each of its own).
    """
    from sim.legs import LEG_NAMES
    from sim.scenarios import build_engine

    out: dict = {}
    clock = time.perf_counter_ns
    for leg in LEG_NAMES:
        for controller in ("sac", "mip"):
            medians, p99s = [], []
            for _ in range(repeat):
                eng = build_engine(leg=leg, controller=controller)
                eng.start()
                eng.run_lockstep(warm)
                tick = eng.tick
                xs = []
                for _ in range(ticks):
                    t0 = clock()
                    tick()
                    xs.append((clock() - t0) / 1000.0)
                xs.sort()
                medians.append(statistics.median(xs))
                p99s.append(xs[int(0.99 * (len(xs) - 1))])
            out[f"{leg}/{controller}"] = {
                "median": min(medians),
                "p99": min(p99s),
                "goal_median": LEG_TICK_GOALS_US[leg] if controller == "mip" else None,
                "parts": _parts(build_engine(leg=leg, controller=controller), ticks=ticks, warm=warm),
            }
    return out


def _parts(eng, *, ticks: int, warm: int) -> dict:
    """Median µs of each stage of ``eng.tick`` (a clock wrapped around each object's call, on the instance)."""
    clock = time.perf_counter_ns
    spent: dict[str, list] = {name: [] for name in STAGES}

    def timed(fn, name: str):
        xs = spent[name]

        def call(*args):
            t0 = clock()
            r = fn(*args)
            xs.append(clock() - t0)
            return r

        return call

    eng.start()
    eng.run_lockstep(warm)
    plant = eng.plant
    plant.read, plant.write = timed(plant.read, "plant_read"), timed(plant.write, "plant_write")
    eng.predictor.step = timed(eng.predictor.step, "predictor")
    eng.controller.step = timed(eng.controller.step, "controller")
    eng.safety.check = timed(eng.safety.check, "safety")
    for xs in spent.values():
        xs.clear()
    tick = eng.tick
    for _ in range(ticks):
        tick()
    return {name: statistics.median(xs) / 1000.0 if xs else None for name, xs in spent.items()}

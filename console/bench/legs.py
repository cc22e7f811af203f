"""Whole-tick cost of every leg of the registry: plant + predictor + SAC/MIP + safety (``Engine.tick``, offline, no sink)."""

from __future__ import annotations

import statistics
import time

__all__ = ["leg_ticks", "LEG_TICK_GOALS_US"]

LEG_TICK_GOALS_US = {"1dof": 15.0, "two-link": 20.0, "bilateral": 40.0}
"""Median goals of issue 11 (µs per tick, MIP)."""


def leg_ticks(*, repeat: int = 3, ticks: int = 3000, warm: int = 2500) -> dict:
    """Per leg and controller: the best median over ``repeat`` runs of ``ticks`` ticks after ``warm`` ticks (µs).

    The warm-up passes the first learned gait cycles, so the median is the
    steady tick; the learning itself runs at a gait event and shows in the p99.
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
            out[f"{leg}/{controller}"] = {"median": min(medians), "p99": min(p99s), "goal_median": LEG_TICK_GOALS_US[leg] if controller == "mip" else None}
    return out

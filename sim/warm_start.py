"""Warm start: what a predictor state file names (pilot, leg, preset), and Table 1 on sine started warm.

A state learned in one trial starts the next (``simulate --warm-start-out`` /
``--warm-start``).  The file names the pilot and the leg it was learned on; a
file learned on another pilot, leg or preset is refused (ParameterError naming
the field), because its lead is the lead *that* leg needed on *that* gait.
"""

from __future__ import annotations

__all__ = ["trial_meta", "warm_table1"]


def trial_meta(*, pilot, leg, preset: str | None) -> dict:
    """The ``meta`` of a state file: {pilot: describe(), leg: to_dict(), preset}."""
    return {"pilot": pilot.describe(), "leg": leg.to_dict(), "preset": preset}


def warm_table1(accel: str = "measured") -> list[dict]:
    """The sine conditions of Table 1, MIP started from the state of one earlier (cold) trial on the same condition.

    Returns, per sine condition: {name, cold: metrics, warm: metrics, sac: metrics,
    ratio_whole_cold, ratio_whole_warm, ratio_steady_warm}.
    """
    from backend.control import AccelParams

    from .leg import LegParams
    from .pilots import make_pilot
    from .scenarios import TABLE1, build_engine, metrics, run_trial

    out = []
    for cond in TABLE1:
        if cond.pilot != "sine":
            continue
        runs = {}
        eng = None
        for key in ("sac", "cold", "warm"):
            eng_prev = eng
            eng = build_engine(controller="sac" if key == "sac" else "mip", predictor="robust", accel=AccelParams(source=accel), pilot=make_pilot("sine"), model_error=cond.model_error)
            if key == "warm":
                meta = trial_meta(pilot=eng.plant.pilot, leg=LegParams(), preset="paper")
                eng.predictor.from_state(eng_prev.predictor.to_state(meta), expect_meta=meta)
            runs[key] = metrics(run_trial(eng, cond.duration))
        s, c, w = runs["sac"], runs["cold"], runs["warm"]
        out.append(
            {
                "name": cond.name,
                "sac": s,
                "cold": c,
                "warm": w,
                "ratio_whole_cold": s["rmse"] / c["rmse"],
                "ratio_whole_warm": s["rmse"] / w["rmse"],
                "ratio_steady_warm": s["rmse_steady"] / w["rmse_steady"],
            }
        )
    return out

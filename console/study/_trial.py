"""The one adapter between a study point and the offline simulator.

This is the only module of ``console.study`` that knows the offline API
(``sim.scenarios`` for the 1-DOF leg, ``sim.two_link`` for the two-link leg);
when that API moves, re-point the three functions here and nothing else.

A *point* is a plain dict (picklable, so Dask can ship it):

    {"leg": "1dof", "duration": 4.0, "rate": 1000.0, "seed": 0,
     "controller": "mip", "model_error": 0.1, "pilot": "sine", "preset": "rig_like",
     "predictor": "ilc", "accel": "measured", "speed": 1.0, "set": ["gains.k_s=50.0", ...]}

(``speed``, walking speed in m/s, is the two-link gait pilot's; ``preset`` the 1-DOF leg's.)

``run_point`` returns a flat dict of metrics; it raises on a bad point (the
runner records the error and goes on).
"""

from __future__ import annotations

import math
import time
from typing import Any

__all__ = ["LEGS", "POINT_KEYS", "check_set_key", "run_point", "gains_of", "METRIC_COLUMNS", "CYCLE_COLUMNS"]

LEGS = ("1dof", "two-link")
POINT_KEYS = ("controller", "model_error", "pilot", "preset", "predictor", "accel", "speed")
"""Keys of a point that are not ``SECTION.FIELD`` overrides (each a ``simulate`` option)."""

METRIC_COLUMNS = (
    "rmse", "mae", "mse", "nmse", "rmse_steady", "tau_h_rms", "tau_h_rms_steady", "tau_h_peak",
    "fault", "saturated_ticks", "n_cycles",
)
"""Figures of one trial (``reproduce``'s metrics; angles in rad, torques in N·m; ``fault``: the
safety fault's name, None when the trial ended without one)."""
CYCLE_COLUMNS = ("cycle_start", "cycle_rmse", "cycle_tau_h_peak", "cycle_tau_h_rms")
"""Per-gait-cycle lists (s, rad, N·m, N·m)."""


def check_set_key(key: str) -> None:
    """Raise ParameterError unless ``key`` names a field that ``simulate --set`` accepts."""
    from backend.params import ParameterError, spec
    from sim.scenarios import OVERRIDABLE

    section, dot, name = key.partition(".")
    if not dot or section not in OVERRIDABLE:
        raise ParameterError(f"study key {key!r}", key, "one of " + ", ".join(POINT_KEYS) + " or SECTION.FIELD with SECTION in " + ", ".join(OVERRIDABLE))
    fields = dict(spec(OVERRIDABLE[section]))
    if name not in fields:
        raise ParameterError(f"study key {key!r}", key, f"a field of {section}: " + ", ".join(fields))


def gains_of(set_items: list[str]) -> dict[str, float]:
    """Every gain (the controller's defaults, then ``gains.*`` of ``set_items``) as {field: value}."""
    from backend.gains import Gains
    from sim.scenarios import parse_overrides

    g = parse_overrides([s for s in set_items if s.startswith("gains.")], {"gains": Gains()})["gains"]
    return g.to_dict()


def run_point(point: dict[str, Any]) -> dict[str, Any]:
    """Run one trial; returns {metric: value} with METRIC_COLUMNS, CYCLE_COLUMNS and ``wall_s``."""
    t0 = time.perf_counter()
    if point["leg"] == "two-link":
        out = _two_link(point)
    else:
        out = _one_dof(point)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _overrides(point: dict, base: dict) -> dict:
    from sim.scenarios import parse_overrides

    items = list(point.get("set", ())) + [f"sensors.seed={int(point['seed'])}"]
    return parse_overrides(items, base)


def _one_dof(point: dict) -> dict:
    from backend.control import AccelParams, PredictorParams
    from sim.rig_like import preset
    from sim.scenarios import build_engine, metrics, run_trial

    leg, sensors = preset(point.get("preset", "paper"))
    base = {
        "leg": leg,
        "sensors": sensors,
        "predictor": PredictorParams(mode=point.get("predictor", "ilc")),
        "accel": AccelParams(source=point.get("accel", "measured")),
    }
    o = _overrides(point, base)
    engine = build_engine(
        controller=point.get("controller", "mip"),
        predictor=o["predictor"],
        accel=o["accel"],
        pilot=point.get("pilot", "sine"),
        model_error=float(point.get("model_error", 0.0)),
        dt=1.0 / float(point.get("rate", 1000.0)),
        leg=o["leg"],
        sensors=o["sensors"],
        gains=o.get("gains"),
        limits=o.get("limits"),
        dmp=o.get("dmp"),
    )
    m = metrics(run_trial(engine, float(point["duration"])))
    out = {k: float(m[k]) for k in METRIC_COLUMNS[:8]}
    cyc = m["cycles"]
    out.update(
        fault=engine.safety.fault,
        saturated_ticks=int(engine.safety.saturated_ticks),
        n_cycles=len(cyc),
        cycle_start=[c["start"] for c in cyc],
        cycle_rmse=[c["rmse"] for c in cyc],
        cycle_tau_h_peak=[c["tau_h_peak"] for c in cyc],
        cycle_tau_h_rms=[c["tau_h_rms"] for c in cyc],
    )
    return out


def _two_link(point: dict) -> dict:
    from backend.params import ParameterError
    from sim.two_link import build_two_link_engine, run_two_link, two_link_dmp_params, two_link_metrics, two_link_predictor_params

    if any(s.startswith("leg.") for s in point.get("set", ())):
        raise ParameterError("leg.*", [s for s in point["set"] if s.startswith("leg.")], "not set on the two-link leg (its leg section is TwoLinkParams)")
    pilot = point.get("pilot", "gait")
    if pilot not in ("gait", "sine"):  # "sine" is the study default; the two-link leg walks
        raise ParameterError("pilot", pilot, "'gait' with leg = 'two-link'")
    mode = point.get("predictor", "ilc")
    base = {"predictor": two_link_predictor_params(mode=mode), "dmp": two_link_dmp_params(features="paper" if mode == "paper" else "zu")}
    from sim.plant import SensorParams

    base["sensors"] = SensorParams()
    o = _overrides(point, base)
    engine = build_two_link_engine(
        controller=point.get("controller", "mip"),
        speed=float(point.get("speed", 1.0)),
        model_error=float(point.get("model_error", 0.2)),
        accel=o.get("accel").source if o.get("accel") is not None else point.get("accel", "measured"),
        dt=1.0 / float(point.get("rate", 1000.0)),
        sensors=o["sensors"],
        gains=o.get("gains"),
        limits=o.get("limits"),
        predictor=o["predictor"],
        dmp=o["dmp"],
    )
    m = two_link_metrics(run_two_link(engine, float(point["duration"])))
    joints = [m["hip"], m["knee"]]
    # both joints together: RMS over joints of the per-joint RMS figures, peaks as the max
    out = {
        "rmse": math.sqrt(sum(j["mse"] for j in joints) / 2),
        "mae": sum(j["mae"] for j in joints) / 2,
        "mse": sum(j["mse"] for j in joints) / 2,
        "nmse": sum(j["nmse"] for j in joints) / 2,
        "rmse_steady": math.sqrt(sum(j["steady"]["mse"] for j in joints) / 2),
        "tau_h_rms": math.sqrt(sum(j["tau_h_rms"] ** 2 for j in joints) / 2),
        "tau_h_rms_steady": math.sqrt(sum(j["steady"]["tau_h_rms"] ** 2 for j in joints) / 2),
        "tau_h_peak": max(j["tau_h_peak"] for j in joints),
        "fault": engine.safety.fault,
        "saturated_ticks": int(engine.safety.saturated_ticks),
        "n_cycles": int(m["cycles"]),
    }
    out.update({c: [] for c in CYCLE_COLUMNS})  # two_link_metrics has no per-cycle figures yet
    return out

"""Write an offline trial's columns as a Rerun recording (batched with send_columns)."""

from __future__ import annotations

import json

import numpy as np
import rerun as rr


GROUPS = {
    "angles": ("theta_h", "theta", "theta_hat"),
    "velocities": ("dtheta_h", "dtheta", "dtheta_hat"),
    "torques": ("tau_h", "tau_hat_h", "tau_c", "tau_cmd"),
}


def write_rrd(path: str, cols: dict[str, np.ndarray], meta: dict, joints: tuple[str, ...] = ("joint",)) -> None:
    """One .rrd with every tick: ``/angles``, ``/velocities``, ``/torques``, ``/predictor`` (one joint), or the same
    per joint under ``/<joint>/...`` with columns ``<field>_<joint>`` (a leg of several joints, ``sim.log`` names)."""
    rec = rr.RecordingStream("mipexo", recording_id=None)
    rec.save(path)
    t = cols["t"]
    times = [rr.TimeColumn("time", duration=t)]
    if len(joints) == 1:
        series = [(f"{group}/{name}", name) for group, names in (*GROUPS.items(), ("predictor", ("phi", "authority"))) for name in names]
    else:
        series = [(f"{j}/{group}/{name}_{j}", f"{name}_{j}") for j in joints for group, names in GROUPS.items() for name in names]
        series += [(f"{j}/predictor/authority_{j}", f"authority_{j}") for j in joints]
        series += [(f"gait/{name}", name) for name in ("phi", "gait_event", "stance", "speed")]
    for entity, name in series:
        rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=cols[name]))
    rec.log("meta/parameters", rr.TextDocument(json.dumps(meta, indent=2), media_type="text/markdown"), static=True)
    rec.flush()
    rec.disconnect()

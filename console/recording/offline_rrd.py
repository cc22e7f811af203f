"""Write an offline trial's columns as a Rerun recording (batched with send_columns)."""

from __future__ import annotations

import json

import numpy as np
import rerun as rr


def write_rrd(path: str, cols: dict[str, np.ndarray], meta: dict) -> None:
    """One .rrd with every tick: angles under /angles, torques under /torques."""
    rec = rr.RecordingStream("mipexo", recording_id=None)
    rec.save(path)
    t = cols["t"]
    times = [rr.TimeColumn("time", duration=t)]
    groups = {
        "angles": ("theta_h", "theta", "theta_hat"),
        "velocities": ("dtheta_h", "dtheta", "dtheta_hat"),
        "torques": ("tau_h", "tau_hat_h", "tau_c", "tau_cmd"),
        "predictor": ("phi", "authority"),
    }
    for group, names in groups.items():
        for name in names:
            rec.send_columns(f"{group}/{name}", indexes=times, columns=rr.Scalars.columns(scalars=cols[name]))
    rec.log("meta/parameters", rr.TextDocument(json.dumps(meta, indent=2), media_type="text/markdown"), static=True)
    rec.flush()
    rec.disconnect()

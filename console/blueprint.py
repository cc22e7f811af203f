"""The default Rerun blueprint of a trial recording: 3D legs, angle and torque plots, gain and event log.

Declared once, as a tree; the recorder hands it to ``RecordingStream.save``
so that every .rrd opens with this layout.
"""

from __future__ import annotations

import rerun.blueprint as rrb

__all__ = ["trial_blueprint", "ENTITY"]

ENTITY = {
    "legs": "/legs",
    "angles": "/angles",
    "torques": "/torques",
    "gains": "/gains",
    "state": "/state",
    "log": "/log",
    "info": "/trial",
}
"""Entity roots of a trial recording."""


def trial_blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="legs",
                    origin=ENTITY["legs"],
                    # looking along +y at the swing plane (x-z), z up, as the viser view
                    eye_controls=rrb.EyeControls3D(position=(0.0, -1.6, -0.25), look_target=(0.0, 0.0, -0.25), eye_up=(0.0, 0.0, 1.0)),
                ),
                rrb.TextLogView(name="gain changes and events", origin=ENTITY["log"]),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="angles (rad): theta_h, theta, theta_hat", origin=ENTITY["angles"]),
                rrb.TimeSeriesView(name="torques (N·m): tau_h, tau_hat_h, tau_c, tau_cmd", origin=ENTITY["torques"]),
                rrb.TimeSeriesView(name="gains", origin=ENTITY["gains"]),
                rrb.TimeSeriesView(name="engine state", origin=ENTITY["state"]),
                row_shares=[3, 3, 2, 2],
            ),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )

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


def trial_blueprint(leg: str = "1dof") -> rrb.Blueprint:
    """The layout for a 1-DOF (``"1dof"``) or a two-link (``"two-link"``) trial."""
    if leg == "two-link":
        return _two_link_blueprint()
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


def _two_link_blueprint() -> rrb.Blueprint:
    """Two-link trial: legs and log on the left; hip and knee angles and torques, gait and state on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="legs",
                    origin=ENTITY["legs"],
                    eye_controls=rrb.EyeControls3D(position=(0.0, -2.6, -0.45), look_target=(0.0, 0.0, -0.45), eye_up=(0.0, 0.0, 1.0)),
                ),
                rrb.TextLogView(name="gain changes and events", origin=ENTITY["log"]),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="hip (rad): theta_h, theta, theta_hat", origin="/hip/angles"),
                rrb.TimeSeriesView(name="knee (rad): theta_h, theta, theta_hat", origin="/knee/angles"),
                rrb.TimeSeriesView(name="hip torques (N·m)", origin="/hip/torques"),
                rrb.TimeSeriesView(name="knee torques (N·m)", origin="/knee/torques"),
                rrb.TimeSeriesView(name="gait: phase, stance, speed, authority", origin="/gait"),
                rrb.TimeSeriesView(name="gains", origin=ENTITY["gains"]),
                row_shares=[3, 3, 2, 2, 2, 2],
            ),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )

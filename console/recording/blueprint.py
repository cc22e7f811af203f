"""The default Rerun blueprint of a trial recording: 3D legs, angle and torque plots, gain and event log.

Declared once, as a tree; the recorder hands it to ``RecordingStream.save``
so that every .rrd opens with this layout.
"""

from __future__ import annotations

import rerun.blueprint as rrb

__all__ = ["trial_blueprint", "ENTITY", "PLOTTED", "plotted_for"]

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


PLOTTED = {
    "angles": ("theta_h", "theta", "theta_hat"),
    "torques": ("tau_h", "tau_hat_h", "tau_c", "tau_cmd"),
    "state": ("phi", "authority", "fault", "gait_event", "mode", "period_err"),
}
"""The 1-DOF layout: ring fields recorded every tick; entity ``/<root>`` holds one Scalars instance per field, in this order
(``period_err`` in µs).  :func:`console.recording.recorder.read_scalars` addresses them as ``/<root>/<field>``."""


def plotted_for(joints: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """What a trial of a leg with these joints records every tick: the one layout, generated from the joint names.

    One joint: :data:`PLOTTED`.  Several: per joint ``<joint>/angles`` and
    ``<joint>/torques`` (named like the CSV: ``theta_h_hip`` ...), the gait
    (pilot's phase in rad, foot contact, walking speed, predictor authority per
    joint) and the engine state; the scalar columns carry the first joint, already
    in ``/<joint>/*``, so they are not recorded twice.
    """
    if len(joints) <= 1:
        return dict(PLOTTED)
    out: dict[str, tuple[str, ...]] = {}
    for j in joints:
        out[f"{j}/angles"] = (f"theta_h_{j}", f"theta_{j}", f"theta_hat_{j}")
        out[f"{j}/torques"] = (f"tau_h_{j}", f"tau_hat_h_{j}", f"tau_c_{j}", f"tau_cmd_{j}")
    out["gait"] = ("gait_phase", "stance", "speed", *(f"authority_{j}" for j in joints))
    out["state"] = PLOTTED["state"]
    return out


def trial_blueprint(leg: str = "1dof", joints: tuple[str, ...] | None = None) -> rrb.Blueprint:
    """The layout of a trial of ``leg`` (its ``joints``: one -> the 1-DOF layout; several -> per-joint views)."""
    if joints is None:
        from sim.legs import leg_spec

        joints = leg_spec(leg).joints
    if len(joints) > 1:
        return _joint_blueprint(tuple(joints))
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


def _joint_blueprint(joints: tuple[str, ...]) -> rrb.Blueprint:
    """A walking leg: legs and log on the left; per-joint angles and torques, gait and gains on the right."""
    far = 2.6 if len(joints) <= 2 else 3.2
    angle_views = [rrb.TimeSeriesView(name=f"{j.replace('_', ' ')} (rad): theta_h, theta, theta_hat", origin=f"/{j}/angles") for j in joints]
    torque_views = [rrb.TimeSeriesView(name=f"{j.replace('_', ' ')} torques (N·m)", origin=f"/{j}/torques") for j in joints]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="legs",
                    origin=ENTITY["legs"],
                    eye_controls=rrb.EyeControls3D(position=(0.0, -far, -0.45), look_target=(0.0, 0.0, -0.45), eye_up=(0.0, 0.0, 1.0)),
                ),
                rrb.TextLogView(name="gain changes and events", origin=ENTITY["log"]),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                *angle_views,
                *torque_views,
                rrb.TimeSeriesView(name="gait: phase, stance, speed, authority", origin="/gait"),
                rrb.TimeSeriesView(name="gains", origin=ENTITY["gains"]),
                row_shares=[3] * len(joints) + [2] * len(joints) + [2, 2],
            ),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )

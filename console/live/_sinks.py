"""The engine sink: one shared-memory ring record per tick, for a leg of any number of joints.

Runs on the control thread: one tuple per tick, no numpy allocation for the
1-DOF leg; a multi-joint leg costs a few ``tolist()`` calls.  The record layout
is ``backend.telemetry.sample_dtype(ring_joints)``; the trial's joints fill
their own per-joint columns, the others stay NaN.
"""

from __future__ import annotations

import time

from backend.telemetry import JOINT_FIELDS, SampleRing, one_dof_tail
from backend.types import Command, PlantState, Prediction

__all__ = ["RingSink"]

_NAN = float("nan")
_TWO_PI = 2.0 * 3.141592653589793


def _vec(v, n: int) -> list:
    """Per-joint floats of a value (an array of shape (n,), or a scalar for every joint)."""
    if isinstance(v, (int, float)):
        return [float(v)] * n
    return v.tolist()


class RingSink:
    """Engine sink: one ring record per tick (ground truth of a simulated plant where it has one).

    Args:
        ring: the shared-memory ring (its dtype has the per-joint columns of ``ring_joints``).
        host: the engine host (tick count, gain sequence, mode, trial, clock).
        plant: the trial's plant.
        joints: the trial's joint names (one name: the 1-DOF leg).
        ring_joints: the joint names of the ring's per-joint columns.
        leg: the trial leg's code in the record's ``leg`` column.
    """

    __slots__ = ("ring", "host", "truth_of", "pilot", "mono", "n", "slots", "width", "tail", "leg")

    def __init__(self, ring: SampleRing, host, plant, *, joints: tuple[str, ...], ring_joints: tuple[str, ...], leg: int = 0) -> None:
        self.ring = ring
        self.host = host
        self.truth_of = plant if hasattr(plant, "truth") else None
        pilot = getattr(plant, "pilot", None)
        self.pilot = pilot if hasattr(pilot, "phase") and hasattr(type(pilot), "speed") else None
        self.mono = time.monotonic
        self.n = len(joints)
        self.slots = [ring_joints.index(j) * len(JOINT_FIELDS) for j in joints] if self.n > 1 else []
        self.width = len(JOINT_FIELDS) * len(ring_joints)
        self.tail = one_dof_tail(ring_joints, leg)
        self.leg = leg

    def __call__(self, state: PlantState, pred: Prediction, cmd: Command, fault: int) -> None:
        h = self.host
        tr = self.truth_of.truth if self.truth_of is not None else state
        if self.n == 1:
            self.ring.publish(
                (
                    h.engine.ticks, self.mono(), state.t,
                    tr.theta_h, tr.dtheta_h, tr.theta, tr.dtheta, pred.theta_hat, pred.dtheta_hat,
                    tr.tau_h, cmd.tau_hat_h, cmd.tau_c, cmd.tau, pred.phi, pred.authority,
                    state.gait_event, fault, h.gain_seq, h.mode_code, h.trial, h.clock.last_err,
                )
                + self.tail
            )
            return
        n = self.n
        # per joint, in JOINT_FIELDS order: theta_h, theta, theta_hat, tau_h, tau_hat_h, tau_c, tau_cmd, authority
        cols = [_vec(v, n) for v in (tr.theta_h, tr.theta, pred.theta_hat, tr.tau_h, cmd.tau_hat_h, cmd.tau_c, cmd.tau, pred.authority)]
        block = [_NAN] * self.width
        for k, base in enumerate(self.slots):
            for f, c in enumerate(cols):
                block[base + f] = c[k]
        pil = self.pilot
        if pil is not None:
            gait_phase = pil.phase(state.t) % _TWO_PI
            speed = pil.speed
        else:
            gait_phase = speed = _NAN
        stance = 1.0 if state.stance else 0.0
        th_h, th, th_hat, tau_h, tau_hat, tau_c, tau, auth = (c[0] for c in cols)
        self.ring.publish(
            (
                h.engine.ticks, self.mono(), state.t,
                th_h, _vec(tr.dtheta_h, n)[0], th, _vec(tr.dtheta, n)[0], th_hat, _vec(pred.dtheta_hat, n)[0],
                tau_h, tau_hat, tau_c, tau, pred.phi, auth,
                state.gait_event, fault, h.gain_seq, h.mode_code, h.trial, h.clock.last_err,
                *block, gait_phase, stance, speed, n, self.leg,
            )
        )

"""Engine sinks: one shared-memory ring record per tick (runs on the control thread: no allocation beyond one tuple)."""

from __future__ import annotations

import time

from backend.telemetry import ONE_DOF_TAIL, SampleRing
from backend.types import Command, PlantState, Prediction

__all__ = ["_Sink", "_TwoLinkSink"]


class _Sink:
    """Engine sink: one ring record per tick (ground truth of a simulated plant where it has one)."""

    __slots__ = ("ring", "host", "truth_of", "mono")

    def __init__(self, ring: SampleRing, host: object, plant) -> None:
        self.ring = ring
        self.host = host
        self.truth_of = plant if hasattr(plant, "truth") else None
        self.mono = time.monotonic

    def __call__(self, state: PlantState, pred: Prediction, cmd: Command, fault: int) -> None:
        h = self.host
        tr = self.truth_of.truth if self.truth_of is not None else state
        self.ring.publish(
            (
                h.engine.ticks,
                self.mono(),
                state.t,
                tr.theta_h,
                tr.dtheta_h,
                tr.theta,
                tr.dtheta,
                pred.theta_hat,
                pred.dtheta_hat,
                tr.tau_h,
                cmd.tau_hat_h,
                cmd.tau_c,
                cmd.tau,
                pred.phi,
                pred.authority,
                state.gait_event,
                fault,
                h.gain_seq,
                h.mode_code,
                h.trial,
                h.clock.last_err,
            )
            + ONE_DOF_TAIL
        )


class _TwoLinkSink:
    """Engine sink of the two-link leg: the hip in the scalar columns, both joints in the per-joint ones.

    Per tick: a few ``tolist()`` calls and one tuple (~12 µs with the ring store); the pilot's gait
    phase is one bisect + a few multiplications.
    """

    __slots__ = ("ring", "host", "truth_of", "pilot", "mono")

    def __init__(self, ring: SampleRing, host: object, plant) -> None:
        self.ring = ring
        self.host = host
        self.truth_of = plant if hasattr(plant, "truth") else None
        self.pilot = getattr(plant, "pilot", None) if hasattr(getattr(plant, "pilot", None), "phase") else None
        self.mono = time.monotonic

    def __call__(self, state: PlantState, pred: Prediction, cmd: Command, fault: int) -> None:
        h = self.host
        tr = self.truth_of.truth if self.truth_of is not None else state
        th_h, th, th_hat, tau_h = _pair(tr.theta_h), _pair(tr.theta), _pair(pred.theta_hat), _pair(tr.tau_h)
        tau_hat, tau_c, tau, auth = _pair(cmd.tau_hat_h), _pair(cmd.tau_c), _pair(cmd.tau), _pair(pred.authority)
        pil = self.pilot
        if pil is not None:
            gait_phase = pil.phase(state.t) % _TWO_PI
            speed = pil.speed
        else:
            gait_phase = speed = _NAN
        stance = 1.0 if (tr.stance if hasattr(tr, "stance") else state.stance) else 0.0
        dth_h, dth, dth_hat = _pair(tr.dtheta_h), _pair(tr.dtheta), _pair(pred.dtheta_hat)
        self.ring.publish(
            (
                h.engine.ticks,
                self.mono(),
                state.t,
                th_h[0],
                dth_h[0],
                th[0],
                dth[0],
                th_hat[0],
                dth_hat[0],
                tau_h[0],
                tau_hat[0],
                tau_c[0],
                tau[0],
                pred.phi,
                auth[0],
                state.gait_event,
                fault,
                h.gain_seq,
                h.mode_code,
                h.trial,
                h.clock.last_err,
                th_h[0], th[0], th_hat[0], tau_h[0], tau_hat[0], tau_c[0], tau[0], auth[0],
                th_h[1], th[1], th_hat[1], tau_h[1], tau_hat[1], tau_c[1], tau[1], auth[1],
                gait_phase,
                stance,
                speed,
                2,
                0,
            )
        )


_NAN = float("nan")
_TWO_PI = 2.0 * 3.141592653589793


def _pair(v) -> tuple[float, float]:
    """(hip, knee) floats of a per-joint value (an array of shape (2,), or a scalar for both)."""
    if isinstance(v, (int, float)):
        return (float(v), float(v))
    a = v.tolist()
    return (a[0], a[1])

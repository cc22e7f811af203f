"""Both legs walking: the gait pilot's left leg and its right leg half a gait cycle behind.

HUALEX is bilateral (hip and knee on both legs).  The pilot is one
:class:`sim.gait.GaitPilot` (one walking speed, one cadence, one phase); the
right leg samples the same pattern at the phase plus pi.  Gait events and
stance are the left foot's: the left heel strike starts the shared gait cycle
that every joint's predictor runs on (eq. 12's one phase).
"""

from __future__ import annotations

import math

from .gait import GaitData, GaitParams, GaitPilot

__all__ = ["BilateralGaitPilot", "LegView"]


class LegView:
    """One leg of a :class:`BilateralGaitPilot`: ``sample(t)`` of that leg's hip and knee."""

    __slots__ = ("pilot", "shift")

    def __init__(self, pilot: GaitPilot, shift: float) -> None:
        self.pilot = pilot
        self.shift = shift

    def sample(self, t: float) -> tuple[float, float, float, float]:
        return self.pilot.sample(t, self.shift)


class BilateralGaitPilot:
    """Left and right hip and knee, ``sample(t) -> (hip_l, knee_l, hip_r, knee_r, d hip_l, ..., d knee_r)``.

    Args:
        params: the gait pilot's parameters (speed, leg length, ...).
        offset: phase of the right leg behind the left (rad; pi = half a cycle).
    """

    name = "gait"

    def __init__(self, params: GaitParams | None = None, *, offset: float = math.pi, data: GaitData | None = None) -> None:
        self.left = GaitPilot(params, data=data)
        self.offset = float(offset)
        self.chains = (LegView(self.left, 0.0), LegView(self.left, self.offset))

    # the walking pilot's face, from the left leg (one speed, one phase)
    params = property(lambda self: self.left.params)
    heel_strike_phase = property(lambda self: self.left.heel_strike_phase)
    speed = property(lambda self: self.left.speed)

    def set_speed(self, v: float, t: float) -> None:
        self.left.set_speed(v, t)

    def sample(self, t: float) -> tuple[float, ...]:
        hl, kl, dhl, dkl = self.left.sample(t)
        hr, kr, dhr, dkr = self.left.sample(t, self.offset)
        return hl, kl, hr, kr, dhl, dkl, dhr, dkr

    def phase(self, t: float) -> float:
        return self.left.phase(t)

    def period(self, t: float = 0.0) -> float:
        return self.left.period(t)

    def contact(self, t: float) -> bool:
        """The left foot's contact (the shared gait cycle's heel strikes)."""
        return self.left.contact(t)

    def contacts(self, t: float) -> tuple[bool, bool]:
        """(left, right) foot contact: each foot is on the ground while its ankle moves backwards relative to the hip."""
        left = self.left
        h, k, dh, dk = left.sample(t, self.offset)
        return left.contact(t), left._ankle_dx(h, k, dh, dk) < 0.0

    def duration(self, n_cycles: int) -> float:
        return self.left.duration(n_cycles)

    def describe(self) -> dict:
        return {**self.left.describe(), "kind": "gait (bilateral)", "right_leg_phase_offset_rad": self.offset}

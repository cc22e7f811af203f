"""Sensitivity amplification (BLEEX SAC), eq. 7, and the acceleration it needs.

    tau_c = m g l sin(theta) + (1 - 1/alpha) (J_hat theta'' + B_hat theta')      (eq. 7)

Eq. 7 needs theta'' while computing the torque that causes it.  Two sources:

``measured`` (default, what a rig has)
    a finite difference of the last two measured velocities (the acceleration
    over the previous period, one step old), optionally low-passed.
``implicit`` (simulation only)
    the algebraic loop solved in closed form with the plant's true J, B and the
    measured interaction torque, as if theta'' were known at the instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import ParameterError, Validated, choice, param

__all__ = ["LegModel", "AccelParams", "AccelEstimator", "ACCEL_MODES"]

ACCEL_MODES = ("measured", "implicit")


@dataclass(frozen=True)
class LegModel(Validated):
    """The controller's model of the 1-DOF leg: J_hat, B_hat (eq. 7) and gravity m g l."""

    J_hat: float = param(0.021924675, lo=0.0, hi=50.0, lo_open=True, unit="kg·m²", doc="estimated inertia J_hat")
    B_hat: float = param(0.05, lo=0.0, hi=50.0, unit="N·m·s/rad", doc="estimated viscous friction B_hat")
    mgl: float = param(0.729 * 9.81 * 0.15, lo=0.0, hi=1e3, unit="N·m", doc="gravity torque amplitude m g l")

    @classmethod
    def with_error(cls, J: float, B: float, mgl: float, model_error: float) -> "LegModel":
        """J_hat = (1 - e) J, B_hat = (1 - e) B: the paper's "e model error" (Sec. 3.3.1)."""
        if not (math.isfinite(model_error) and 0.0 <= model_error < 1.0):
            raise ParameterError("model_error", model_error, "in [0, 1)")
        return cls(J_hat=(1.0 - model_error) * J, B_hat=(1.0 - model_error) * B, mgl=mgl)


@dataclass(frozen=True)
class AccelParams(Validated):
    """How eq. 7 gets theta''."""

    source: str = choice("measured", ACCEL_MODES, doc="measured: finite difference (rigs); implicit: closed form (simulation only)")
    cutoff_hz: float = param(0.0, lo=0.0, hi=5000.0, unit="Hz", doc="first-order low-pass on the measured acceleration (0: none)")


class AccelEstimator:
    """One-step-old finite difference of the measured velocity with an optional first-order low-pass."""

    def __init__(self, params: AccelParams, dt: float) -> None:
        self.params = params
        self.dt = dt
        fc = params.cutoff_hz
        self._alpha = 1.0 if fc <= 0 else 1.0 - math.exp(-2.0 * math.pi * fc * dt)
        self.reset()

    def reset(self) -> None:
        self._v_prev = None
        self.value = 0.0

    def update(self, dtheta: float) -> float:
        """Feed this tick's measured velocity; returns the acceleration estimate (rad/s²)."""
        if self._v_prev is not None:
            raw = (dtheta - self._v_prev) / self.dt
            self.value += self._alpha * (raw - self.value)
        self._v_prev = dtheta
        return self.value

"""MIP (Sec. 2): tau = tau_hat_h (eq. 6) + tau_c (eq. 7); SAC is the same with no predictor torque.

One controller class serves both, so the operator can switch MIP <-> SAC during
a trial: the predictor's authority is slewed over ``switch_time`` instead of
stepping, and the predictor keeps running (and learning) in SAC mode.
"""

from __future__ import annotations

import math

from ..gains import Gains
from ..params import ParameterError
from ..types import Command, PlantState, Prediction
from .sac import AccelEstimator, AccelParams, LegModel

__all__ = ["MipController", "BlendedController", "ModeBlend", "CONTROLLER_MODES"]

CONTROLLER_MODES = ("mip", "sac")


class ModeBlend:
    """MIP <-> SAC selector whose weight on the predictor torque ramps over ``switch_time``.

    Shared by the 1-DOF and the two-link controllers: a switch never steps the torque.
    """

    def __init__(self, mode: str, dt: float, switch_time: float) -> None:
        self.dt = float(dt)
        self.switch_time = float(switch_time)
        self.weight = 1.0
        self.set_mode(mode, immediate=True)

    def set_mode(self, mode: str, *, immediate: bool = False) -> None:
        if mode not in CONTROLLER_MODES:
            raise ParameterError("controller", mode, "one of 'mip', 'sac'")
        self.mode = mode
        self.target = 1.0 if mode == "mip" else 0.0
        if immediate:
            self.weight = self.target

    def reset(self) -> None:
        self.weight = self.target

    def advance(self) -> float:
        """This tick's weight (0: SAC, 1: MIP)."""
        w, target = self.weight, self.target
        if w != target:
            s = self.dt / self.switch_time if self.switch_time > 0 else 1.0
            w = min(target, w + s) if target > w else max(target, w - s)
            self.weight = w
        return w


class BlendedController:
    """The face both controllers share: a name, the MIP/SAC mode and its blended switch.

    Subclasses set ``self.accel`` and ``self.blend`` in ``__init__``.
    """

    accel: AccelEstimator
    blend: ModeBlend

    @property
    def name(self) -> str:
        return self.blend.mode

    @property
    def mode(self) -> str:
        return self.blend.mode

    def set_mode(self, mode: str, *, immediate: bool = False) -> None:
        """Switch to "mip" or "sac"; the predictor torque is blended over ``switch_time``."""
        self.blend.set_mode(mode, immediate=immediate)

    def reset(self) -> None:
        self.accel.reset()
        self.blend.reset()


class MipController(BlendedController):
    """MIP / SAC for the 1-DOF leg.

    Args:
        model: the controller's model (J_hat, B_hat, m g l).
        mode: "mip" or "sac".
        accel: acceleration source for eq. 7.
        dt: control period (s).
        plant_J, plant_B: the simulated plant's true J and B; required by the
            ``implicit`` acceleration source only (simulation only).
        switch_time: seconds over which a mode switch blends the predictor in/out.
    """

    def __init__(
        self,
        model: LegModel,
        *,
        mode: str = "mip",
        accel: AccelParams | None = None,
        dt: float = 1e-3,
        plant_J: float | None = None,
        plant_B: float | None = None,
        switch_time: float = 0.2,
    ) -> None:
        self.model = model
        self.accel_params = accel if accel is not None else AccelParams()
        self.dt = dt
        self.switch_time = switch_time
        if self.accel_params.source == "implicit" and (plant_J is None or plant_B is None):
            raise ParameterError("accel.source", "implicit", "'measured' unless the plant's true J and B are given (simulation only)")
        self.plant_J, self.plant_B = plant_J, plant_B
        self.accel = AccelEstimator(self.accel_params, dt)
        self.blend = ModeBlend(mode, dt, switch_time)

    def step(self, state: PlantState, pred: Prediction, gains: Gains) -> Command:
        th, dth = state.theta, state.dtheta
        blend = self.blend
        w = blend.weight
        if w != blend.target:  # a mode switch under way (ModeBlend.advance)
            w = blend.advance()
        a = w * pred.authority  # no torque step on a mode switch
        # eq. 6: tau_hat_h = k_s (theta_hat_h - theta) + k_d (dtheta_hat_h - dtheta)
        tau_hat = 0.0 if a == 0.0 else a * (gains.k_s * (pred.theta_hat - th) + gains.k_d * (pred.dtheta_hat - dth))
        m = self.model
        c = 1.0 - 1.0 / gains.alpha
        grav = m.mgl * math.sin(th)
        if self.accel_params.source == "implicit":
            # eq. 7 with theta'' from eq. 8 at this instant, solved for tau_c in closed form
            J, B = self.plant_J, self.plant_B
            r = c * m.J_hat / J
            tau_h = 0.0 if math.isnan(state.tau_h) else state.tau_h
            tau_c = (grav * (1.0 - r) + r * (tau_hat + tau_h - B * dth) + c * m.B_hat * dth) / (1.0 - r)
            self.accel.update(dth)
        else:
            ddth = self.accel.update(dth)
            tau_c = grav + c * (m.J_hat * ddth + m.B_hat * dth)  # eq. 7
        return Command(tau_hat + tau_c, tau_hat, tau_c, True)

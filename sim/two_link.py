"""The HUALEX swing leg in simulation: two-link dynamics (eq. 9-10 corrected), its SimPlant and trials.

The dynamics functions live in :mod:`backend.control.two_link_model` (the
controller's model needs them too) and are re-exported here.  The plant
mirrors the 1-DOF :class:`sim.plant.SimPlant`: RK4, the last torque held over
the control period, the pilot coupled joint by joint through eq. 13,

    tau_h = k_c (x_h - x) + k_b (x_h' - x'),

and the same sensor model (:class:`sim.plant.SensorParams`).  Gait events and
stance come from the pilot's simulated foot contact (:class:`sim.gait.GaitPilot`).
The leg is the top-fixed two-link swing model through the whole cycle: the
ground reaction of stance (the paper's three-link stance model, Fig. 5) is not
simulated.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from backend.control.two_link_model import (
    HIP_OFFSET,
    JOINTS,
    TwoLinkParams,
    _terms,
    coriolis,
    coriolis_matrix,
    energy,
    forward_dynamics,
    friction,
    gravity,
    joint_terms,
    mass_matrix,
    to_joint,
    to_paper,
)
from backend.types import Command, PlantState

from .gait import GaitParams, GaitPilot
from .plant import SensorParams, check_timing, delayed

__all__ = [
    "TwoLinkParams",
    "mass_matrix",
    "coriolis",
    "coriolis_matrix",
    "gravity",
    "friction",
    "energy",
    "forward_dynamics",
    "joint_terms",
    "to_joint",
    "to_paper",
    "rk4_step",
    "TwoLinkPlant",
    "TwoLinkTruth",
    "JOINTS",
    "HUALEX_SPEEDS",
    "TwoLinkLog",
    "build_two_link_engine",
    "run_two_link",
    "two_link_metrics",
    "two_link_predictor_params",
    "two_link_dmp_params",
    "two_link_urdf",
    "leg_1dof_urdf",
    "URDF_DIR",
]


def _accel(p: TwoLinkParams, t1, t2, d1, d2, u1, u2, kc, kb):
    """q'' of eq. 9 with the coupling's state-dependent part (-kc q - kb q') folded in."""
    M11, M12, M22, C1, C2, G1, G2 = _terms(p, t1, t2, d1, d2)
    r1 = u1 - kc * t1 - (kb + p.B1) * d1 - C1 - G1
    r2 = u2 - kc * t2 - (kb + p.B2) * d2 - C2 - G2
    det = M11 * M22 - M12 * M12
    return (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det


def rk4_step(p: TwoLinkParams, t: float, q: tuple, dq: tuple, tau: tuple, h: float, pilot=None):
    """One RK4 step of eq. 9 (+ eq. 13) in paper coordinates with ``tau`` (paper coordinates) held.

    Args:
        q, dq, tau: pairs of floats (theta1, theta2), ...
        pilot: None (free leg) or an object with ``sample(t) -> (hip, knee, dhip, dknee)``
            in joint coordinates (:class:`sim.gait.GaitPilot`).
    Returns:
        (q, dq) at t + h as pairs of floats.
    """
    t1, t2 = q
    d1, d2 = dq
    h2 = 0.5 * h
    if pilot is None:
        kc = kb = 0.0
        u = ((tau[0], tau[1]),) * 3
    else:
        kc, kb = p.k_c, p.k_b
        us = []
        for ts in (t, t + h2, t + h):
            hh, kk, dh, dk = pilot.sample(ts)
            # the pilot in paper coordinates: theta1 = hip - pi/2, theta2 = -knee
            us.append((tau[0] + kc * (hh - HIP_OFFSET) + kb * dh, tau[1] - kc * kk - kb * dk))
        u = us
    a1, b1 = _accel(p, t1, t2, d1, d2, *u[0], kc, kb)
    x1, x2, v1, v2 = t1 + h2 * d1, t2 + h2 * d2, d1 + h2 * a1, d2 + h2 * b1
    a2, b2 = _accel(p, x1, x2, v1, v2, *u[1], kc, kb)
    y1, y2, w1, w2 = t1 + h2 * v1, t2 + h2 * v2, d1 + h2 * a2, d2 + h2 * b2
    a3, b3 = _accel(p, y1, y2, w1, w2, *u[1], kc, kb)
    z1, z2, s1, s2 = t1 + h * w1, t2 + h * w2, d1 + h * a3, d2 + h * b3
    a4, b4 = _accel(p, z1, z2, s1, s2, *u[2], kc, kb)
    h6 = h / 6.0
    return (
        (t1 + h6 * (d1 + 2.0 * v1 + 2.0 * w1 + s1), t2 + h6 * (d2 + 2.0 * v2 + 2.0 * w2 + s2)),
        (d1 + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4), d2 + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)),
    )


@dataclass(slots=True)
class TwoLinkTruth:
    """Ground truth of the last read, joint coordinates (a rig has no such thing)."""

    t: float
    theta: np.ndarray
    dtheta: np.ndarray
    theta_h: np.ndarray
    dtheta_h: np.ndarray
    tau_h: np.ndarray
    stance: bool


class TwoLinkPlant:
    """The simulated two-link leg with its walking pilot, behind the Plant interface.

    States and torques at the interface are in joint coordinates (hip, knee
    flexion), arrays of shape (2,).  ``read`` integrates from the plant's time
    to ``t`` with the last written torque held, in ``substeps`` RK4 steps per
    control period; the exoskeleton starts strapped to the pilot.  A gait event
    is raised on the tick the pilot's foot touches down (swing -> stance of the
    simulated foot contact) and on the first tick.

    Args:
        pilot: a :class:`sim.gait.GaitPilot` (default: 1.0 m/s).
        leg: physical parameters (default: ``TwoLinkParams()``, uniform rods).
        sensors: sensor model (default: ideal).
        dt: control period (s).
        substeps: RK4 steps per control period.
    """

    def __init__(
        self,
        pilot: GaitPilot | None = None,
        leg: TwoLinkParams | None = None,
        sensors: SensorParams | None = None,
        *,
        dt: float = 1e-3,
        substeps: int = 1,
    ) -> None:
        check_timing("TwoLinkPlant", dt, substeps)
        self.pilot = pilot if pilot is not None else GaitPilot(GaitParams())
        self.leg = leg if leg is not None else TwoLinkParams()
        self.sensors = sensors if sensors is not None else SensorParams()
        self.dt = float(dt)
        self.substeps = substeps
        self.start()

    # -- Plant interface -------------------------------------------------------
    def start(self) -> None:
        h, k, dh, dk = self.pilot.sample(0.0)
        self._t = 0.0
        self._q = (h - HIP_OFFSET, -k)
        self._dq = (dh, -dk)
        self._tau = (0.0, 0.0)
        self._stance = self.pilot.contact(0.0)
        self._first = True
        self._rng = np.random.default_rng(self.sensors.seed)
        self._delay: deque[PlantState] = deque()
        self.saturated_ticks = 0
        z = np.zeros(2)
        self.truth = TwoLinkTruth(0.0, np.array([h, k]), np.array([dh, dk]), np.array([h, k]), np.array([dh, dk]), z, self._stance)

    def read(self, t: float, dt: float) -> PlantState:
        if t > self._t:
            n = max(1, round((t - self._t) / self.dt)) * self.substeps
            h = (t - self._t) / n
            q, dq, t0 = self._q, self._dq, self._t
            leg, tau, pilot = self.leg, self._tau, self.pilot
            for i in range(n):
                q, dq = rk4_step(leg, t0 + i * h, q, dq, tau, h, pilot)
            self._q, self._dq, self._t = q, dq, t
        return self._measure()

    def write(self, cmd: Command) -> None:
        if not cmd.enable:
            self._tau = (0.0, 0.0)
            return
        tau = np.broadcast_to(np.asarray(cmd.tau, dtype=float), (2,))
        lim = self.sensors.torque_limit
        if lim > 0.0 and np.any(np.abs(tau) > lim):
            tau = np.clip(tau, -lim, lim)
            self.saturated_ticks += 1
        self._tau = (float(tau[0]), -float(tau[1]))  # joint -> paper coordinates

    def stop(self) -> None:
        self._tau = (0.0, 0.0)

    # -- sensors ---------------------------------------------------------------
    def _measure(self) -> PlantState:
        t = self._t
        x = np.array([self._q[0] + HIP_OFFSET, -self._q[1]])
        v = np.array([self._dq[0], -self._dq[1]])
        hh, kk, dh, dk = self.pilot.sample(t)
        xh, vh = np.array([hh, kk]), np.array([dh, dk])
        leg = self.leg
        tau_h = leg.k_c * (xh - x) + leg.k_b * (vh - v)
        stance = self.pilot.contact(t)
        event = 1 if (self._first or (stance and not self._stance)) else 0
        self._first = False
        self._stance = stance
        self.truth = TwoLinkTruth(t, x, v, xh, vh, tau_h, stance)
        s = self.sensors
        xm, vm, taum = x, v, tau_h
        if s.encoder_counts:
            qz = 2.0 * math.pi / s.encoder_counts
            xm = np.round(x / qz) * qz
        if s.velocity_noise:
            vm = v + s.velocity_noise * self._rng.standard_normal(2)
        if s.torque_noise:
            taum = tau_h + s.torque_noise * self._rng.standard_normal(2)
        state = PlantState(t=t, theta=xm, dtheta=vm, theta_h=xh, dtheta_h=vh, tau_h=taum, gait_event=event, stance=stance)
        return delayed(self._delay, state, s.delay_ticks)

    def energy(self) -> float:
        """Mechanical energy of the exoskeleton leg now (J)."""
        return energy(self._q, self._dq, self.leg)

    def describe(self) -> dict:
        return {
            "leg": self.leg.to_dict(),
            "sensors": self.sensors.to_dict(),
            "pilot": self.pilot.describe(),
            "dt": self.dt,
            "substeps": self.substeps,
            "integrator": "RK4, torque held over the control period",
            "coordinates": "joint: hip flexion = theta1 + pi/2, knee flexion = -theta2 (rad)",
        }


from ._two_link_trials import (  # noqa: E402  (re-exported: the trials are built from the plant above)
    HUALEX_SPEEDS,
    LOG_FIELDS,  # noqa: F401
    TWO_LINK_KERNELS,  # noqa: F401
    TwoLinkLog,
    build_two_link_engine,
    run_two_link,
    two_link_dmp_params,
    two_link_metrics,
    two_link_predictor_params,
)
from .urdf import URDF_DIR, leg_1dof_urdf, two_link_urdf  # noqa: E402  (re-exported)

"""The single-DOF exoskeleton leg of eq. 8 coupled to the pilot through eq. 13.

    J th'' + B th' + m g l sin(th) = tau_cmd + tau_h                       (eq. 8)
    tau_h = k_c (th_h - th) + k_b (th_h' - th')                            (eq. 13)

theta = 0 hangs straight down.  The default link is the paper's
0.3 x 0.03 x 0.03 m aluminium bar rotating about one end (docs/PAPER.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from backend.params import Validated, param

__all__ = ["LegParams", "rk4_step", "energy", "ALUMINIUM_DENSITY"]

ALUMINIUM_DENSITY = 2700.0  # kg/m^3


@dataclass(frozen=True)
class LegParams(Validated):
    """Physical parameters of the 1-DOF leg and of the pilot coupling (SI)."""

    J: float = param(0.021924675, lo=0.0, hi=50.0, lo_open=True, unit="kg·m²", doc="inertia about the joint (eq. 8)")
    B: float = param(0.05, lo=0.0, hi=50.0, unit="N·m·s/rad", doc="viscous joint friction (eq. 8); not given in the paper")
    m: float = param(0.729, lo=0.0, hi=100.0, unit="kg", doc="link mass")
    l: float = param(0.15, lo=0.0, hi=2.0, unit="m", doc="joint to centre of mass")
    g: float = param(9.81, lo=0.0, hi=20.0, unit="m/s²", doc="gravity")
    length: float = param(0.3, lo=0.0, hi=2.0, lo_open=True, unit="m", doc="link length (drawing only)")
    k_c: float = param(100.0, lo=0.0, hi=1e5, unit="N·m/rad", doc="pilot coupling stiffness (eq. 13)")
    k_b: float = param(10.0, lo=0.0, hi=1e4, unit="N·m·s/rad", doc="pilot coupling damping (eq. 13)")

    @classmethod
    def aluminium_bar(cls, length: float = 0.3, width: float = 0.03, **overrides) -> "LegParams":
        """A square aluminium bar of ``length`` x ``width`` x ``width`` about one end.

        m = rho L w^2,  J = m (L^2/3 + w^2/12),  l = L/2.
        """
        m = ALUMINIUM_DENSITY * length * width * width
        J = m * (length**2 / 3.0 + width**2 / 12.0)
        return cls(**{"J": J, "m": m, "l": length / 2.0, "length": length, **overrides})

    @property
    def mgl(self) -> float:
        return self.m * self.g * self.l


def energy(p: LegParams, theta: float, dtheta: float) -> float:
    """Kinetic + potential energy of the passive leg (J), zero at rest hanging down."""
    return 0.5 * p.J * dtheta * dtheta + p.mgl * (1.0 - math.cos(theta))


def rk4_step(
    p: LegParams,
    t: float,
    theta: float,
    dtheta: float,
    tau: float,
    h: float,
    pilot: Callable[[float], tuple[float, float]] | None,
    pilot_end: list | None = None,
    pilot_start: list | None = None,
) -> tuple[float, float]:
    """One classical Runge-Kutta step of eq. 8 (+ eq. 13) with ``tau`` held over ``h``.

    The pilot is evaluated once per distinct stage time (t, t + h/2, t + h); the
    sample at t + h is stored in ``pilot_end[0:2]`` when a list is given (the
    plant's sensors reuse it).  ``pilot_start[0:2]``, when given, is the pilot's
    sample at t (the last step's end: a pilot is a function of time), not asked again.

    Args:
        pilot: t -> (theta_h, dtheta_h); None for the free (uncoupled) leg.
    Returns:
        (theta, dtheta) at t + h.
    """
    J_inv = 1.0 / p.J
    B, mgl, sin = p.B, p.m * p.g * p.l, math.sin
    h2 = 0.5 * h
    if pilot is None:
        kc = kb = 0.0
        u1 = u2 = u4 = tau
    else:
        kc, kb = p.k_c, p.k_b
        # eq. 13 split: the pilot part of tau_h is known in advance at each stage time
        xh, vh = pilot(t) if pilot_start is None else (pilot_start[0], pilot_start[1])
        u1 = tau + kc * xh + kb * vh
        xh, vh = pilot(t + h2)
        u2 = tau + kc * xh + kb * vh
        xh, vh = pilot(t + h)
        u4 = tau + kc * xh + kb * vh
        if pilot_end is not None:
            pilot_end[0], pilot_end[1] = xh, vh
    Bk = B + kb
    a1 = (u1 - kc * theta - Bk * dtheta - mgl * sin(theta)) * J_inv
    x2, v2 = theta + h2 * dtheta, dtheta + h2 * a1
    a2 = (u2 - kc * x2 - Bk * v2 - mgl * sin(x2)) * J_inv
    x3, v3 = theta + h2 * v2, dtheta + h2 * a2
    a3 = (u2 - kc * x3 - Bk * v3 - mgl * sin(x3)) * J_inv
    x4, v4 = theta + h * v3, dtheta + h * a3
    a4 = (u4 - kc * x4 - Bk * v4 - mgl * sin(x4)) * J_inv
    h6 = h / 6.0
    return theta + h6 * (dtheta + 2.0 * v2 + 2.0 * v3 + v4), dtheta + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)

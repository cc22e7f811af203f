"""The top-fixed two-link swing leg of Sec. 3.1.2 (eqs. 9-10, corrected): parameters and dynamics.

    M(q) q'' + C(q, q') + G(q) + B q' = tau                                  (eq. 9)

Paper coordinates ``q = (theta1, theta2)``: link 1 is the **thigh** (it hangs
from the hip), theta1 is measured from the x-axis (forward), theta2 is the knee
angle of link 2 relative to link 1, gravity points along -y.  Hanging straight
down is q = (-pi/2, 0).  For link i with mass m_i, length l_i, centre of mass
at c_i from its proximal joint and inertia I_i about its centre of mass:

    M11 = I1 + m1 c1^2 + I2 + m2 (l1^2 + c2^2 + 2 l1 c2 cos theta2)
    M12 = M21 = I2 + m2 (c2^2 + l1 c2 cos theta2),   M22 = I2 + m2 c2^2
    C   = h [-(2 theta1' theta2' + theta2'^2), theta1'^2],   h = m2 l1 c2 sin theta2
    G   = [(m1 c1 + m2 l1) g cos theta1 + m2 g c2 cos(theta1 + theta2),  m2 g c2 cos(theta1 + theta2)]

For uniform rods (c = l/2, I = m l^2/12) this is eq. 10 with the slips of the
print corrected (docs/PAPER.md): M22 = m2 l2^2 / 3, not 2/3.

Joint coordinates ``x = (hip, knee)`` are what the engine, the pilot data and
the console use: hip flexion x1 = theta1 + pi/2 (0 = thigh vertical, positive
= thigh forward), knee flexion x2 = -theta2 (0 = straight, positive = shank
folded back).  x = S q + x0 with S = diag(1, -1), so torques map by tau_x =
S tau_q and M_x = S M S, C_x = S C, G_x = S G (:func:`joint_terms`).

This module lives in ``backend`` because the controller (eq. 11) needs the
same functions as the simulator; ``sim.two_link`` re-exports them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import ParameterError, Validated, param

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
    "HIP_OFFSET",
    "JOINTS",
]

HIP_OFFSET = math.pi / 2
"""x1 = theta1 + HIP_OFFSET (hip flexion from the paper's theta1)."""

JOINTS = ("hip", "knee")


@dataclass(frozen=True)
class TwoLinkParams(Validated):
    """Physical parameters of the two-link leg (SI).  Link 1 = thigh, link 2 = shank.

    Defaults: uniform rods sized for the paper's pilot B (1.74 m): segment
    lengths 0.245 H and 0.246 H (Winter's anthropometric proportions), link
    masses of a light exoskeleton leg (3.0 kg thigh, 2.0 kg shank).  The paper
    gives no HUALEX parameters ("the design parameters of the 3-dimensional
    model are used"), so these are assumptions, stated in docs/HUALEX.md.
    """

    m1: float = param(3.0, lo=0.0, hi=100.0, lo_open=True, unit="kg", doc="thigh link mass m1")
    l1: float = param(0.4263, lo=0.0, hi=2.0, lo_open=True, unit="m", doc="thigh length l1 (hip to knee)")
    c1: float = param(0.21315, lo=0.0, hi=2.0, unit="m", doc="hip to thigh centre of mass")
    I1: float = param(3.0 * 0.4263**2 / 12.0, lo=0.0, hi=50.0, unit="kg·m²", doc="thigh inertia about its centre of mass")
    m2: float = param(2.0, lo=0.0, hi=100.0, lo_open=True, unit="kg", doc="shank link mass m2")
    l2: float = param(0.4280, lo=0.0, hi=2.0, lo_open=True, unit="m", doc="shank length l2 (knee to ankle)")
    c2: float = param(0.2140, lo=0.0, hi=2.0, unit="m", doc="knee to shank centre of mass")
    I2: float = param(2.0 * 0.4280**2 / 12.0, lo=0.0, hi=50.0, unit="kg·m²", doc="shank inertia about its centre of mass")
    g: float = param(9.81, lo=0.0, hi=20.0, unit="m/s²", doc="gravity (along -y)")
    B1: float = param(0.5, lo=0.0, hi=50.0, unit="N·m·s/rad", doc="hip viscous friction (not given in the paper)")
    B2: float = param(0.5, lo=0.0, hi=50.0, unit="N·m·s/rad", doc="knee viscous friction (not given in the paper)")
    k_c: float = param(100.0, lo=0.0, hi=1e5, unit="N·m/rad", doc="pilot coupling stiffness per joint (eq. 13)")
    k_b: float = param(10.0, lo=0.0, hi=1e4, unit="N·m·s/rad", doc="pilot coupling damping per joint (eq. 13)")
    width: float = param(0.05, lo=0.0, hi=0.5, lo_open=True, unit="m", doc="link cross-section (drawing and URDF only)")

    def _check(self) -> None:
        if self.c1 > self.l1:
            raise ParameterError("TwoLinkParams.c1", self.c1, f"at most l1 = {self.l1:g} m")
        if self.c2 > self.l2:
            raise ParameterError("TwoLinkParams.c2", self.c2, f"at most l2 = {self.l2:g} m")

    @classmethod
    def uniform_rods(cls, m1: float, l1: float, m2: float, l2: float, **overrides) -> "TwoLinkParams":
        """Homogeneous rods: c_i = l_i / 2, I_i = m_i l_i^2 / 12 (the assumption behind eq. 10)."""
        base = dict(m1=m1, l1=l1, c1=0.5 * l1, I1=m1 * l1 * l1 / 12.0, m2=m2, l2=l2, c2=0.5 * l2, I2=m2 * l2 * l2 / 12.0)
        base.update(overrides)
        return cls(**base)

    def scaled(self, factor: float) -> "TwoLinkParams":
        """Masses, inertias and frictions times ``factor`` (the paper's "e model error" with factor = 1 - e)."""
        if not (math.isfinite(factor) and 0.0 < factor <= 10.0):
            raise ParameterError("TwoLinkParams.scaled.factor", factor, "in (0, 10]")
        return self.replace(m1=self.m1 * factor, m2=self.m2 * factor, I1=self.I1 * factor, I2=self.I2 * factor, B1=self.B1 * factor, B2=self.B2 * factor)

    @property
    def hip_to_ankle(self) -> float:
        return self.l1 + self.l2


# --- the terms, on scalars (the simulator's inner loop) ------------------------------


_CONSTS: dict[int, tuple] = {}
"""Configuration-independent products per parameter set (by identity; the simulator and the
controller call :func:`_terms` several times a tick with the plant's, the identified and the design parameters)."""


def _consts(p: TwoLinkParams) -> tuple:
    hit = _CONSTS.get(id(p))
    if hit is not None and hit[0] is p:
        return hit[1]
    m2l1c2 = p.m2 * p.l1 * p.c2
    a22 = p.I2 + p.m2 * p.c2 * p.c2
    k11 = p.I1 + p.m1 * p.c1 * p.c1 + a22 + p.m2 * p.l1 * p.l1
    g1 = (p.m1 * p.c1 + p.m2 * p.l1) * p.g
    g2 = p.m2 * p.g * p.c2
    out = (m2l1c2, a22, k11, g1, g2)
    if len(_CONSTS) > 64:
        _CONSTS.clear()
    _CONSTS[id(p)] = (p, out)
    return out


def _terms(p: TwoLinkParams, t1: float, t2: float, d1: float, d2: float):
    """(M11, M12, M22, C1, C2, G1, G2) in paper coordinates, scalar math only.

    The products that do not depend on the configuration are computed once per
    parameter set, in the same order as the full expressions (the results are
    the same to the last bit).
    """
    m2l1c2, a22, k11, g1, g2 = _consts(p)
    c, s = math.cos(t2), math.sin(t2)
    M11 = k11 + 2.0 * m2l1c2 * c
    M12 = a22 + m2l1c2 * c
    h = m2l1c2 * s
    C1 = -h * (2.0 * d1 * d2 + d2 * d2)
    C2 = h * d1 * d1
    g12 = g2 * math.cos(t1 + t2)
    G1 = g1 * math.cos(t1) + g12
    return M11, M12, a22, C1, C2, G1, g12


# --- public functions, on arrays ---------------------------------------------------------


def _q(q) -> tuple[float, float]:
    q = np.asarray(q, dtype=float)
    if q.shape != (2,):
        raise ParameterError("q", q, "an array of shape (2,)")
    return float(q[0]), float(q[1])


def mass_matrix(q, p: TwoLinkParams) -> np.ndarray:
    """M(q) of eq. 9 (kg·m²), shape (2, 2), paper coordinates."""
    t1, t2 = _q(q)
    M11, M12, M22, *_ = _terms(p, t1, t2, 0.0, 0.0)
    return np.array([[M11, M12], [M12, M22]])


def coriolis(q, dq, p: TwoLinkParams) -> np.ndarray:
    """The velocity vector C(q, q') of eq. 9 (N·m), shape (2,): h [-(2 q1' q2' + q2'^2), q1'^2]."""
    t1, t2 = _q(q)
    d1, d2 = _q(dq)
    _, _, _, C1, C2, _, _ = _terms(p, t1, t2, d1, d2)
    return np.array([C1, C2])


def coriolis_matrix(q, dq, p: TwoLinkParams) -> np.ndarray:
    """The Christoffel matrix C_m(q, q') with C_m q' = coriolis(q, q') and M' - 2 C_m skew-symmetric."""
    t1, t2 = _q(q)
    d1, d2 = _q(dq)
    h = p.m2 * p.l1 * p.c2 * math.sin(t2)
    return np.array([[-h * d2, -h * (d1 + d2)], [h * d1, 0.0]])


def gravity(q, p: TwoLinkParams) -> np.ndarray:
    """G(q) of eq. 9 (N·m), shape (2,): the gradient of the potential energy."""
    t1, t2 = _q(q)
    *_, G1, G2 = _terms(p, t1, t2, 0.0, 0.0)
    return np.array([G1, G2])


def friction(dq, p: TwoLinkParams) -> np.ndarray:
    """Viscous joint friction B q' (N·m)."""
    d1, d2 = _q(dq)
    return np.array([p.B1 * d1, p.B2 * d2])


def energy(q, dq, p: TwoLinkParams) -> float:
    """Kinetic + potential energy (J), zero at rest hanging straight down."""
    t1, t2 = _q(q)
    d1, d2 = _q(dq)
    M11, M12, M22, *_ = _terms(p, t1, t2, 0.0, 0.0)
    T = 0.5 * (M11 * d1 * d1 + 2.0 * M12 * d1 * d2 + M22 * d2 * d2)
    V = p.g * ((p.m1 * p.c1 + p.m2 * p.l1) * (math.sin(t1) + 1.0) + p.m2 * p.c2 * (math.sin(t1 + t2) + 1.0))
    return T + V


def forward_dynamics(q, dq, tau, p: TwoLinkParams) -> np.ndarray:
    """q'' from eq. 9 with joint friction: M q'' = tau - C - G - B q' (paper coordinates)."""
    t1, t2 = _q(q)
    d1, d2 = _q(dq)
    u1, u2 = _q(tau)
    M11, M12, M22, C1, C2, G1, G2 = _terms(p, t1, t2, d1, d2)
    r1 = u1 - C1 - G1 - p.B1 * d1
    r2 = u2 - C2 - G2 - p.B2 * d2
    det = M11 * M22 - M12 * M12
    return np.array([(M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det])


# --- joint (anatomical) coordinates ------------------------------------------------------------


def to_paper(x, dx=None):
    """Joint coordinates (hip, knee flexion) -> paper coordinates (theta1, theta2) [, velocities]."""
    x = np.asarray(x, dtype=float)
    q = np.array([x[0] - HIP_OFFSET, -x[1]])
    if dx is None:
        return q
    dx = np.asarray(dx, dtype=float)
    return q, np.array([dx[0], -dx[1]])


def to_joint(q, dq=None):
    """Paper coordinates (theta1, theta2) -> joint coordinates (hip, knee flexion) [, velocities]."""
    q = np.asarray(q, dtype=float)
    x = np.array([q[0] + HIP_OFFSET, -q[1]])
    if dq is None:
        return x
    dq = np.asarray(dq, dtype=float)
    return x, np.array([dq[0], -dq[1]])


def joint_terms(x, dx, p: TwoLinkParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, C, G) in joint coordinates: M_x = S M S, C_x = S C, G_x = S G with S = diag(1, -1).

    Friction keeps its form: B_x = B (diagonal).
    """
    M11, M12, M22, C1, C2, G1, G2 = _terms(p, float(x[0]) - HIP_OFFSET, -float(x[1]), float(dx[0]), -float(dx[1]))
    return np.array([[M11, -M12], [-M12, M22]]), np.array([C1, -C2]), np.array([G1, -G2])

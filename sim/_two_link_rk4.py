"""RK4 of the two-link chain (eq. 9 + eq. 13) on scalars, in the paper's coordinates (the simulator's inner loop)."""

from __future__ import annotations

import math

from backend.control.two_link_model import HIP_OFFSET, TwoLinkParams, _consts, _terms

__all__ = ["rk4_step"]


def _accel(p: TwoLinkParams, t1, t2, d1, d2, u1, u2, kc, kb):
    """q'' of eq. 9 with the coupling's state-dependent part (-kc q - kb q') folded in."""
    M11, M12, M22, C1, C2, G1, G2 = _terms(p, t1, t2, d1, d2)
    r1 = u1 - kc * t1 - (kb + p.B1) * d1 - C1 - G1
    r2 = u2 - kc * t2 - (kb + p.B2) * d2 - C2 - G2
    det = M11 * M22 - M12 * M12
    return (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det


def rk4_step(p: TwoLinkParams, t: float, q: tuple, dq: tuple, tau: tuple, h: float, pilot=None):
    """One RK4 step of eq. 9 (+ eq. 13) in paper coordinates with ``tau`` (paper coordinates) held.

    :func:`_accel` unrolled four times (the simulator's inner loop: a call and
    the parameter look-ups cost as much as the arithmetic); every expression is
    :func:`_accel`'s, in its order, so the result is the same to the last bit.

    Args:
        q, dq, tau: pairs of floats (theta1, theta2), ...
        pilot: None (free leg) or an object with ``sample(t) -> (hip, knee, dhip, dknee)``
            in joint coordinates (:class:`sim.gait.GaitPilot`).
    Returns:
        (q, dq) at t + h as pairs of floats.
    """
    t1, t2 = q
    d1, d2 = dq
    tau1, tau2 = tau
    h2 = 0.5 * h
    m2l1c2, a22, k11, g1, g2 = _consts(p)
    if pilot is None:
        kc = kb = 0.0
        ua1 = ub1 = uc1 = tau1
        ua2 = ub2 = uc2 = tau2
    else:
        kc, kb = p.k_c, p.k_b
        sample = pilot.sample
        # the pilot in paper coordinates: theta1 = hip - pi/2, theta2 = -knee
        hh, kk, dh, dk = sample(t)
        ua1, ua2 = tau1 + kc * (hh - HIP_OFFSET) + kb * dh, tau2 - kc * kk - kb * dk
        hh, kk, dh, dk = sample(t + h2)
        ub1, ub2 = tau1 + kc * (hh - HIP_OFFSET) + kb * dh, tau2 - kc * kk - kb * dk
        hh, kk, dh, dk = sample(t + h)
        uc1, uc2 = tau1 + kc * (hh - HIP_OFFSET) + kb * dh, tau2 - kc * kk - kb * dk
    f1, f2 = kb + p.B1, kb + p.B2
    m2 = 2.0 * m2l1c2
    cos, sin = math.cos, math.sin
    # stage 1 at (t1, t2, d1, d2)
    c, hs, g12 = cos(t2), m2l1c2 * sin(t2), g2 * cos(t1 + t2)
    M11, M12 = k11 + m2 * c, a22 + m2l1c2 * c
    r1 = ua1 - kc * t1 - f1 * d1 - (-hs * (2.0 * d1 * d2 + d2 * d2)) - (g1 * cos(t1) + g12)
    r2 = ua2 - kc * t2 - f2 * d2 - hs * d1 * d1 - g12
    det = M11 * a22 - M12 * M12
    a1, b1 = (a22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det
    # stage 2
    x1, x2, v1, v2 = t1 + h2 * d1, t2 + h2 * d2, d1 + h2 * a1, d2 + h2 * b1
    c, hs, g12 = cos(x2), m2l1c2 * sin(x2), g2 * cos(x1 + x2)
    M11, M12 = k11 + m2 * c, a22 + m2l1c2 * c
    r1 = ub1 - kc * x1 - f1 * v1 - (-hs * (2.0 * v1 * v2 + v2 * v2)) - (g1 * cos(x1) + g12)
    r2 = ub2 - kc * x2 - f2 * v2 - hs * v1 * v1 - g12
    det = M11 * a22 - M12 * M12
    a2, b2 = (a22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det
    # stage 3
    y1, y2, w1, w2 = t1 + h2 * v1, t2 + h2 * v2, d1 + h2 * a2, d2 + h2 * b2
    c, hs, g12 = cos(y2), m2l1c2 * sin(y2), g2 * cos(y1 + y2)
    M11, M12 = k11 + m2 * c, a22 + m2l1c2 * c
    r1 = ub1 - kc * y1 - f1 * w1 - (-hs * (2.0 * w1 * w2 + w2 * w2)) - (g1 * cos(y1) + g12)
    r2 = ub2 - kc * y2 - f2 * w2 - hs * w1 * w1 - g12
    det = M11 * a22 - M12 * M12
    a3, b3 = (a22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det
    # stage 4
    z1, z2, s1, s2 = t1 + h * w1, t2 + h * w2, d1 + h * a3, d2 + h * b3
    c, hs, g12 = cos(z2), m2l1c2 * sin(z2), g2 * cos(z1 + z2)
    M11, M12 = k11 + m2 * c, a22 + m2l1c2 * c
    r1 = uc1 - kc * z1 - f1 * s1 - (-hs * (2.0 * s1 * s2 + s2 * s2)) - (g1 * cos(z1) + g12)
    r2 = uc2 - kc * z2 - f2 * s2 - hs * s1 * s1 - g12
    det = M11 * a22 - M12 * M12
    a4, b4 = (a22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det
    h6 = h / 6.0
    return (
        (t1 + h6 * (d1 + 2.0 * v1 + 2.0 * w1 + s1), t2 + h6 * (d2 + 2.0 * v2 + 2.0 * w2 + s2)),
        (d1 + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4), d2 + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)),
    )

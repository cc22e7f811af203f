"""RK4 of the two-link chain (eq. 9 + eq. 13) on scalars, in the paper's coordinates (the simulator's inner loop)."""

from __future__ import annotations

from backend.control.two_link_model import HIP_OFFSET, TwoLinkParams, _terms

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

"""Colours, labels, cameras and small geometry helpers of the viser view."""

from __future__ import annotations

import math

__all__ = ["COLORS", "ARROW_M_PER_NM", "LABELS", "TWO_LINK_ONLY", "CAMERAS"]

COLORS = {
    "pilot": (150, 150, 150),
    "exo": (31, 119, 180),
    "pred": (255, 127, 14),
    "tau": (214, 39, 40),
}

ARROW_M_PER_NM = 0.3
"""Drawn length of the interaction-torque arrow per N·m."""

LABELS = {
    "k_s": "k_s (N·m/rad)",
    "k_d": "k_d (N·m·s/rad)",
    "alpha": "α",
    "lam": "λ",
    "learn_gain": "learn gain L",
    "k_c": "k_c (N·m/rad)",
    "k_b": "k_b (N·m·s/rad)",
    "model_error": "model error",
    "amplitude": "pilot amplitude (rad)",
    "omega": "pilot ω (rad/s)",
    "speed": "walking speed (m/s)",
}

TWO_LINK_ONLY = ("speed",)
"""Simulation knobs with their own control in the two-link folder (not in *Simulation*)."""

CAMERAS = {
    # leg: (position, look_at)
    "1dof": ((0.15, -1.3, -0.15), (0.0, 0.0, -0.3)),
    "two-link": ((0.2, -2.3, -0.35), (0.0, 0.0, -0.5)),
    "bilateral": ((1.6, -1.9, 0.1), (0.0, 0.0, -0.5)),
}


def _slider_range(md: dict) -> tuple[float, float, float]:
    lo, hi = float(md["lo"]), float(md["hi"])
    span = hi - lo
    step = 10 ** round(math.log10(span / 1000.0)) if span > 0 else 1.0
    if md.get("lo_open"):
        lo += step
    if md.get("hi_open"):
        hi -= step
    return lo, hi, step


def _quat_y(theta: float) -> tuple[float, float, float, float]:
    """wxyz of a rotation by ``theta`` about +y (theta = 0: hanging along -z)."""
    h = 0.5 * (theta if math.isfinite(theta) else 0.0)
    return (math.cos(h), 0.0, math.sin(h), 0.0)


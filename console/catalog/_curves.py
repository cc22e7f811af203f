"""Plot-ready views of a recorded trial: decimated time series and curves aligned by gait cycle.

A gait cycle runs from one gait event (``state/gait_event``, the heel strike;
in simulation the pilot's own phase crossing) to the next; each cycle is
resampled on a common phase grid of ``n`` points in [0, 1], so two trials of
different cadence overlay cycle by cycle.  Only complete cycles count (the
run's end is no heel strike: a trailing fragment stretched to a whole cycle
would not overlay).
For the two-link leg the 1-DOF names carry the hip.
"""

from __future__ import annotations

import math

import numpy as np

from ._rrd import TrialData

__all__ = ["time_series", "cycle_bounds", "cycle_curves", "SIGNALS"]

SIGNALS = ("theta_h", "theta", "theta_hat", "tau_h")
"""Signals of the plots (rad, rad, rad, N·m)."""


def _json(a: np.ndarray) -> list:
    return [None if not math.isfinite(v) else round(float(v), 7) for v in a]


def time_series(data: TrialData, *, points: int = 800) -> dict:
    """At most ``points`` samples per signal (every k-th tick) against engine time ``t`` (s)."""
    n = data.n
    if n == 0:
        return {"t": [], **{s: [] for s in SIGNALS}}
    step = max(1, math.ceil(n / max(2, points)))
    sel = slice(0, n, step)
    out = {"t": _json(data.columns["t"][sel])}
    for s in SIGNALS:
        if s in data.columns:
            out[s] = _json(data.columns[s][sel])
    return out


def cycle_bounds(data: TrialData) -> list[tuple[int, int]]:
    """(first row, end row) of each gait cycle from one gait event to the next."""
    if data.n < 2 or "gait_event" not in data.columns:
        return []
    starts = list(np.flatnonzero(data.columns["gait_event"] > 0.5))
    return [(a, b) for a, b in zip(starts[:-1], starts[1:]) if b - a >= 2]


def cycle_curves(data: TrialData, *, n: int = 101) -> dict:
    """Every gait cycle of the trial on the phase grid, and their mean.

    Returns:
        ``{"phase": [n], "cycles": [{"start", "period", signal: [n], "error": [n]}], "mean": {signal: [n], "error": [n]}}``,
        ``error`` = θ_h − θ (rad).
    """
    phase = np.linspace(0.0, 1.0, n)
    cols = data.columns
    cycles, stack = [], {s: [] for s in (*SIGNALS, "error")}
    for a, b in cycle_bounds(data):
        t = cols["t"][a:b]
        if t[-1] <= t[0]:
            continue
        u = (t - t[0]) / (t[-1] - t[0])
        one = {"start": float(t[0]), "period": float(t[-1] - t[0])}
        for s in SIGNALS:
            if s in cols:
                y = np.interp(phase, u, cols[s][a:b])
                one[s] = _json(y)
                stack[s].append(y)
        if "theta_h" in cols and "theta" in cols:
            e = np.interp(phase, u, cols["theta_h"][a:b] - cols["theta"][a:b])
            one["error"] = _json(e)
            stack["error"].append(e)
        cycles.append(one)
    mean = {s: _json(np.mean(v, axis=0)) for s, v in stack.items() if v}
    return {"phase": _json(phase), "cycles": cycles, "mean": mean}

"""A pilot read from a CSV file: ``t,theta_h[,heel_strike]`` (s, rad; any sampling).

* The angle is interpolated by a natural cubic spline (C2); the velocity is the
  spline's derivative, so theta_h and dtheta_h are consistent.
* ``heel_strike`` (optional): 1 on the row where a gait cycle starts, else 0.
* Without it, cycle starts come from the **mid-range detector**: with
  lo = min + 0.25 (max - min) and mid = min + 0.5 (max - min) of the file's
  angle, a cycle starts at each upward crossing of ``mid`` (its time linearly
  interpolated between the two rows) that follows a visit below ``lo``.  On a
  knee curve this is the swing-phase flexion, once per stride; on a sine, its
  upward zero crossing.
* The gait phase is piecewise linear in time between cycle starts (2 pi per
  cycle), extended before the first and after the last with the nearest
  cycle's period.
* Time is shifted so the first row is t = 0.  Asking for a time past the last
  row raises :class:`ParameterError` (a run longer than the file is refused
  before it starts by ``simulate``).
"""

from __future__ import annotations

import bisect
import csv
import math
from pathlib import Path

import numpy as np

from backend.params import ParameterError

__all__ = ["FilePilot", "natural_spline", "detect_cycle_starts"]

TWO_PI = 2.0 * math.pi


def natural_spline(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Second derivatives M_i of the natural cubic spline through (t_i, y_i) (M_0 = M_n = 0)."""
    n = t.size
    h = np.diff(t)
    M = np.zeros(n)
    if n < 3:
        return M
    # tridiagonal system for M_1..M_{n-2} (Thomas algorithm)
    a = h[:-1].copy()
    b = 2.0 * (h[:-1] + h[1:])
    c = h[1:].copy()
    d = 6.0 * ((y[2:] - y[1:-1]) / h[1:] - (y[1:-1] - y[:-2]) / h[:-1])
    m = b.size
    cp, dp = np.empty(m), np.empty(m)
    cp[0], dp[0] = c[0] / b[0], d[0] / b[0]
    for i in range(1, m):
        den = b[i] - a[i] * cp[i - 1]
        cp[i] = c[i] / den
        dp[i] = (d[i] - a[i] * dp[i - 1]) / den
    x = np.empty(m)
    x[-1] = dp[-1]
    for i in range(m - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]
    M[1:-1] = x
    return M


def detect_cycle_starts(t: np.ndarray, y: np.ndarray) -> list[float]:
    """Cycle starts by the mid-range detector (module docstring)."""
    lo_v, hi_v = float(np.min(y)), float(np.max(y))
    lo, mid = lo_v + 0.25 * (hi_v - lo_v), lo_v + 0.5 * (hi_v - lo_v)
    armed = False
    out = []
    for i in range(1, t.size):
        if y[i - 1] < lo:
            armed = True
        if armed and y[i - 1] < mid <= y[i]:
            out.append(float(t[i - 1] + (mid - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1])))
            armed = False
    return out


class FilePilot:
    """A pilot trajectory from a CSV file (see the module docstring).

    Args:
        path: the CSV file, with a header row naming ``t`` and ``theta_h`` (and
            optionally ``heel_strike``).
    """

    name = "file"

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        t, y, hs = _read(Path(path))
        t = t - t[0]
        self._t, self._y = t, y
        self._M = natural_spline(t, y)
        self._tl, self._yl, self._Ml = t.tolist(), y.tolist(), self._M.tolist()
        if hs is not None:
            starts = [float(x) for x in t[hs > 0.5]]
            self.detector = "heel_strike column"
        else:
            starts = detect_cycle_starts(t, y)
            self.detector = "mid-range upward crossing"
        if len(starts) < 2:
            raise ParameterError("pilot-file", self.path, f"a file with at least two gait cycle starts ({self.detector} found {len(starts)})")
        self.starts = starts
        self.end = float(t[-1])

    def duration(self, n_cycles: int | None = None) -> float:
        """Length of the file (s); with ``n_cycles``, the time of that many cycles from the first start."""
        if n_cycles is None:
            return self.end
        k = min(n_cycles, len(self.starts) - 1)
        return self.starts[k] - self.starts[0]

    def __call__(self, t: float) -> tuple[float, float]:
        tl = self._tl
        if t > self.end + 1e-9 or t < -1e-9:
            raise ParameterError("pilot.t", t, f"within the pilot file's [0, {self.end:g}] s ({self.path})")
        i = min(max(bisect.bisect_right(tl, t) - 1, 0), len(tl) - 2)
        t0, t1 = tl[i], tl[i + 1]
        h = t1 - t0
        A, B = (t1 - t) / h, (t - t0) / h
        y0, y1, M0, M1 = self._yl[i], self._yl[i + 1], self._Ml[i], self._Ml[i + 1]
        y = A * y0 + B * y1 + ((A**3 - A) * M0 + (B**3 - B) * M1) * h * h / 6.0
        dy = (y1 - y0) / h + (-(3 * A * A - 1) * M0 + (3 * B * B - 1) * M1) * h / 6.0
        return y, dy

    def phase(self, t: float) -> float:
        s = self.starts
        k = bisect.bisect_right(s, t) - 1
        k = min(max(k, 0), len(s) - 2)
        return TWO_PI * (k + (t - s[k]) / (s[k + 1] - s[k]))

    def describe(self) -> dict:
        return {"kind": self.name, "path": self.path, "rows": len(self._tl), "duration": self.end, "cycle_starts": len(self.starts), "detector": self.detector}


def _read(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise ParameterError("pilot-file", str(path), "a readable CSV file", str(exc)) from None
    if not rows:
        raise ParameterError("pilot-file", str(path), "a CSV with a header t,theta_h[,heel_strike]", "empty file")
    head = [c.strip() for c in rows[0]]
    if "t" not in head or "theta_h" not in head:
        raise ParameterError("pilot-file", str(path), "a CSV whose header names t and theta_h (optionally heel_strike)", f"header {head}")
    it, iy = head.index("t"), head.index("theta_h")
    ih = head.index("heel_strike") if "heel_strike" in head else None
    data = []
    for n, r in enumerate(rows[1:], start=2):
        if not r or all(not c.strip() for c in r):
            continue
        try:
            data.append([float(r[it]), float(r[iy]), float(r[ih]) if ih is not None else 0.0])
        except (ValueError, IndexError):
            raise ParameterError(f"pilot-file row {n}", r, "numbers in the t, theta_h (, heel_strike) columns") from None
    arr = np.array(data, dtype=float).reshape(-1, 3)
    if arr.shape[0] < 4 or not np.all(np.isfinite(arr)):
        raise ParameterError("pilot-file", str(path), "at least 4 rows of finite numbers")
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise ParameterError("pilot-file t", str(path), "strictly increasing times")
    return arr[:, 0], arr[:, 1], (arr[:, 2] if ih is not None else None)

"""Pilot trajectories theta_h(t) of Sec. 3.2.1 ("given in advance").

Each pilot is a callable ``t -> (theta_h, dtheta_h)`` with an unwrapped gait
phase ``phase(t)`` (rad): a gait cycle starts (heel strike, the rig's plantar
sensor) each time the phase crosses a multiple of 2 pi.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from backend.params import ParameterError

__all__ = ["SinePilot", "MultiPilot", "make_pilot", "PILOTS", "MULTI_CYCLES"]

TWO_PI = 2.0 * math.pi


class SinePilot:
    """theta_h = A sin(omega t): the paper's rhythmic pattern (2 pi rad/s, pi/6)."""

    name = "sine"

    def __init__(self, amplitude: float = math.pi / 6, omega: float = TWO_PI) -> None:
        if not (math.isfinite(amplitude) and 0 < amplitude <= 1.5):
            raise ParameterError("pilot.amplitude", amplitude, "in (0, 1.5] rad")
        if not (math.isfinite(omega) and 0.5 <= omega <= 40):
            raise ParameterError("pilot.omega", omega, "in [0.5, 40] rad/s")
        self.amplitude = float(amplitude)
        self.omega = float(omega)

    def __call__(self, t: float) -> tuple[float, float]:
        w = self.omega * t
        return self.amplitude * math.sin(w), self.amplitude * self.omega * math.cos(w)

    def phase(self, t: float) -> float:
        return self.omega * t

    def describe(self) -> dict:
        return {"kind": self.name, "amplitude": self.amplitude, "omega": self.omega}


def _smooth(s: float) -> tuple[float, float, float]:
    """Quintic smoothstep S, its derivative and its integral on [0, 1] (C2 at both ends)."""
    s2 = s * s
    s3 = s2 * s
    S = s3 * (10.0 - 15.0 * s + 6.0 * s2)
    dS = 30.0 * s2 * (1.0 - s) * (1.0 - s)
    iS = s2 * s2 * (2.5 - 3.0 * s + s2)
    return S, dS, iS


# The default `multi` pattern: 9 gait cycles, three walking patterns, two switches.
MULTI_CYCLES: tuple[tuple[float, float], ...] = (
    (math.pi / 6, TWO_PI),
    (math.pi / 6, TWO_PI),
    (math.pi / 6, TWO_PI),
    (math.pi / 4, 2 * TWO_PI),
    (math.pi / 4, 2 * TWO_PI),
    (math.pi / 4, 2 * TWO_PI),
    (math.pi / 4, TWO_PI),
    (math.pi / 4, TWO_PI),
    (math.pi / 4, TWO_PI),
)


class MultiPilot:
    """Sine cycles of changing amplitude and frequency, C2-smooth at the joins.

    theta_h = A(t) sin(phi(t)), phi' = omega(t).  A and omega are constant
    within a cycle and change by a quintic smoothstep over ``blend`` seconds
    centred on each join, so theta_h is C2 (the paper's "optimizations at the
    connection points").  After the last cycle the last pattern goes on, or,
    with ``repeat=True``, the list starts again (through one more join).

    Args:
        cycles: (amplitude rad, angular frequency rad/s) per gait cycle.
        blend: width of each transition (s); must be below half the shortest cycle.
    """

    name = "multi"

    def __init__(self, cycles=MULTI_CYCLES, blend: float = 0.2, repeat: bool = False, repeats: int = 50) -> None:
        cycles = tuple((float(a), float(w)) for a, w in cycles)
        if not cycles:
            raise ParameterError("pilot.cycles", cycles, "a non-empty list of (amplitude, omega)")
        for a, w in cycles:
            SinePilot(a, w)  # validates the ranges
        shortest = min(TWO_PI / w for _, w in cycles)
        if not (0.0 < blend < 0.5 * shortest):
            raise ParameterError("pilot.blend", blend, f"in (0, {0.5 * shortest:g}) s (half the shortest cycle)")
        self.cycles = cycles
        self.blend = float(blend)
        seq = list(cycles) * repeats if repeat else list(cycles)
        self.repeat = repeat
        # Breakpoints: window k spans [a_k, a_k + blend] around the join after cycle k.
        self._A = [a for a, _ in seq]
        self._w = [w for _, w in seq]
        joins = np.cumsum([TWO_PI / w for w in self._w])[:-1]
        self._a = [float(j) - 0.5 * blend for j in joins]
        # phase at the start of each constant segment / window, integrated exactly
        self._phi_a: list[float] = []
        phi, t_prev = 0.0, 0.0
        for k, a in enumerate(self._a):
            phi += self._w[k] * (a - t_prev)  # constant segment k up to the window
            self._phi_a.append(phi)
            dw = self._w[k + 1] - self._w[k]
            phi += self._w[k] * blend + dw * blend * _smooth(1.0)[2]
            t_prev = a + blend

    def _locate(self, t: float) -> tuple[float, float, float, float]:
        """(A, dA/dt, phi, omega) at time t."""
        k = bisect.bisect_right(self._a, t) - 1  # last window starting at or before t
        if k < 0:
            w = self._w[0]
            return self._A[0], 0.0, w * t, w
        if k + 1 >= len(self._A):  # after the last join: the last pattern goes on
            k = len(self._A) - 2
        a = self._a[k]
        b = self.blend
        if t < a + b:  # inside window k
            s = (t - a) / b
            S, dS, iS = _smooth(s)
            A0, A1 = self._A[k], self._A[k + 1]
            w0, w1 = self._w[k], self._w[k + 1]
            A = A0 + (A1 - A0) * S
            dA = (A1 - A0) * dS / b
            w = w0 + (w1 - w0) * S
            phi = self._phi_a[k] + w0 * (t - a) + (w1 - w0) * b * iS
            return A, dA, phi, w
        w = self._w[k + 1]
        phi_end = self._phi_a[k] + self._w[k] * b + (w - self._w[k]) * b * 0.5
        return self._A[k + 1], 0.0, phi_end + w * (t - a - b), w

    def __call__(self, t: float) -> tuple[float, float]:
        A, dA, phi, w = self._locate(t)
        s, c = math.sin(phi), math.cos(phi)
        return A * s, dA * s + A * w * c

    def phase(self, t: float) -> float:
        return self._locate(t)[2]

    def duration(self, n_cycles: int | None = None) -> float:
        """Time of the first ``n_cycles`` cycles (default: one pass of the pattern)."""
        n = len(self.cycles) if n_cycles is None else n_cycles
        return float(sum(TWO_PI / w for w in self._w[:n]))

    def describe(self) -> dict:
        return {"kind": self.name, "cycles": [list(c) for c in self.cycles], "blend": self.blend, "repeat": self.repeat}


PILOTS = ("sine", "multi")


def make_pilot(kind: str, **kwargs) -> SinePilot | MultiPilot:
    """A pilot by name: ``sine`` or ``multi``."""
    if kind == "sine":
        return SinePilot(**kwargs)
    if kind == "multi":
        return MultiPilot(**kwargs)
    raise ParameterError("pilot", kind, "one of " + ", ".join(repr(p) for p in PILOTS))

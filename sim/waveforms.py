"""Periodic pilots beyond the pure sine: a shape (a Fourier series in the gait phase) on a phase law.

    theta_h(t) = A(t) s(phi(t)),   dtheta_h = A s'(phi) phi' + A' s(phi)

``s`` is a finite Fourier series (exact derivative, evaluated by the angle
recurrence: one sin/cos per call), ``phi`` is the unwrapped gait phase (a gait
cycle starts where it crosses a multiple of 2 pi).  Built on it:

* :func:`harmonics_pilot` -- a sine plus its 2nd and 3rd harmonics;
* :func:`knee_pilot` -- the normal-walking knee curve of ``assets/gait`` (sim.gait)
  as a 1-DOF pilot, centred on its mean, at a walking speed's stride period;
* :class:`ChirpPhase` -- a frequency that swings by +-``depth`` around omega0.
"""

from __future__ import annotations

import math

import numpy as np

from backend.params import ParameterError

__all__ = ["ChirpPhase", "ConstantPhase", "FourierPilot", "harmonics_pilot", "knee_pilot"]

TWO_PI = 2.0 * math.pi


class ConstantPhase:
    """phi = omega t."""

    def __init__(self, omega: float) -> None:
        self.omega = float(omega)

    def __call__(self, t: float) -> tuple[float, float]:
        """(phi, dphi/dt) at t."""
        return self.omega * t, self.omega

    def describe(self) -> dict:
        return {"law": "constant", "omega": self.omega}


class ChirpPhase:
    """omega(t) = omega0 (1 + depth sin(2 pi t / T_mod)), phi integrated exactly (phi(0) = 0).

    Args:
        omega0: centre angular frequency (rad/s).
        depth: relative swing of the frequency, in [0, 0.5].
        mod_period: period T_mod of the frequency swing (s).
    """

    def __init__(self, omega0: float, depth: float, mod_period: float) -> None:
        if not (0.0 <= depth <= 0.5):
            raise ParameterError("pilot.depth", depth, "in [0, 0.5]")
        if not (mod_period > 0.0 and math.isfinite(mod_period)):
            raise ParameterError("pilot.mod_period", mod_period, "a finite number > 0 s")
        self.omega0, self.depth, self.mod_period = float(omega0), float(depth), float(mod_period)
        self._wm = TWO_PI / self.mod_period

    def __call__(self, t: float) -> tuple[float, float]:
        w0, d, wm = self.omega0, self.depth, self._wm
        return w0 * t + w0 * d * (1.0 - math.cos(wm * t)) / wm, w0 * (1.0 + d * math.sin(wm * t))

    def describe(self) -> dict:
        return {"law": "chirp", "omega0": self.omega0, "depth": self.depth, "mod_period": self.mod_period}


class FourierPilot:
    """theta_h = amplitude * sum_k (a_k cos k phi + b_k sin k phi) on a phase law.

    Args:
        name: the pilot's kind, as ``describe`` reports it.
        cos, sin: coefficients a_k, b_k for k = 1..K (rad per unit amplitude).
        phase: a phase law ``t -> (phi, phi')`` (:class:`ConstantPhase`, :class:`ChirpPhase`).
        amplitude: scale A (the coefficients are multiplied by it).
        offset: constant added (rad).
    """

    def __init__(self, name: str, cos, sin, phase, *, amplitude: float = 1.0, offset: float = 0.0) -> None:
        a = [float(x) for x in cos]
        b = [float(x) for x in sin]
        if len(a) != len(b) or not a or not all(math.isfinite(x) for x in a + b):
            raise ParameterError("pilot.coefficients", (len(a), len(b)), "two equal-length finite lists (k = 1..K)")
        self.name = name
        self.a, self.b = a, b
        self.phase_law = phase
        self.amplitude = float(amplitude)
        self.offset = float(offset)
        self._ak = [self.amplitude * x for x in a]
        self._bk = [self.amplitude * x for x in b]

    def shape(self, phi: float) -> tuple[float, float]:
        """(A s(phi), A s'(phi)) by the angle recurrence."""
        c1, s1 = math.cos(phi), math.sin(phi)
        ck, sk = c1, s1
        y = dy = 0.0
        k = 1
        for a, b in zip(self._ak, self._bk, strict=True):
            y += a * ck + b * sk
            dy += k * (b * ck - a * sk)
            ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
            k += 1
        return y, dy

    def __call__(self, t: float) -> tuple[float, float]:
        phi, w = self.phase_law(t)
        y, dy = self.shape(phi)
        return self.offset + y, dy * w

    def phase(self, t: float) -> float:
        return self.phase_law(t)[0]

    def period(self) -> float:
        """The nominal period 2 pi / omega (s)."""
        law = self.phase_law
        return TWO_PI / (law.omega if isinstance(law, ConstantPhase) else law.omega0)

    def duration(self, n_cycles: int) -> float:
        return n_cycles * self.period()

    def describe(self) -> dict:
        return {"kind": self.name, "amplitude": self.amplitude, "offset": self.offset, "cos": self.a, "sin": self.b, "phase": self.phase_law.describe()}


def harmonics_pilot(amplitude: float, omega: float, *, h2: float = 0.3, h3: float = 0.15, phase2: float = 0.6, phase3: float = 1.9, depth: float = 0.0, mod_period: float = 10.0) -> FourierPilot:
    """A sine with 2nd and 3rd harmonics of relative size h2, h3 (and phases), optionally chirped."""
    law = ChirpPhase(omega, depth, mod_period) if depth > 0 else ConstantPhase(omega)
    cos = [0.0, h2 * math.sin(phase2), h3 * math.sin(phase3)]
    sin = [1.0, h2 * math.cos(phase2), h3 * math.cos(phase3)]
    return FourierPilot("harmonics", cos, sin, law, amplitude=amplitude)


def knee_pilot(speed: float = 1.0, *, scale: float = 1.0, n_harmonics: int = 12, period: float | None = None, depth: float = 0.0, mod_period: float = 10.0) -> FourierPilot:
    """The knee flexion curve of normal walking at ``speed`` (m/s), centred on its mean, as a 1-DOF pilot.

    Phase 0 is the data's 0 % (initial contact, the heel strike).  ``period``
    overrides the stride period of the data's speed-cadence law.
    """
    from .gait import pattern_for_speed, stride_period

    _, knee = pattern_for_speed(speed)
    M = knee.size
    spec = np.fft.rfft(knee)[1 : n_harmonics + 1] * (2.0 / M)
    omega = TWO_PI / (stride_period(speed) if period is None else period)
    law = ChirpPhase(omega, depth, mod_period) if depth > 0 else ConstantPhase(omega)
    pilot = FourierPilot("knee", spec.real.tolist(), (-spec.imag).tolist(), law, amplitude=scale)
    pilot.speed = float(speed)
    return pilot

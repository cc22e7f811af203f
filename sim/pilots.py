"""Pilot trajectories theta_h(t) of Sec. 3.2.1 ("given in advance").

Each pilot is a callable ``t -> (theta_h, dtheta_h)`` with an unwrapped gait
phase ``phase(t)`` (rad): a gait cycle starts (heel strike, the rig's plantar
sensor) each time the phase crosses a multiple of 2 pi.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from dataclasses import dataclass

from backend.params import ParameterError, Validated, param, spec

__all__ = ["SinePilot", "MultiPilot", "make_pilot", "pilot_from_settings", "split_pilot_settings", "PILOTS", "PILOT_PARAMS", "MULTI_CYCLES"]

TWO_PI = 2.0 * math.pi


class SinePilot:
    """theta_h = A sin(omega t): the paper's rhythmic pattern (2 pi rad/s, pi/6)."""

    name = "sine"

    def __init__(self, amplitude: float = math.pi / 6, omega: float = TWO_PI, *, period: float | None = None) -> None:
        if not (math.isfinite(amplitude) and 0 < amplitude <= 1.5):
            raise ParameterError("pilot.amplitude", amplitude, "in (0, 1.5] rad")
        if period is not None:
            if not (math.isfinite(period) and TWO_PI / 40 <= period <= TWO_PI / 0.5):
                raise ParameterError("pilot.period", period, f"in [{TWO_PI / 40:.4g}, {TWO_PI / 0.5:.4g}] s")
            omega = TWO_PI / period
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




# -- pilots by name + parameters (a registry the CLI, the suite and the live console share) --------


def _omega(omega: float, period: float) -> float:
    return TWO_PI / period if period > 0.0 else omega


@dataclass(frozen=True)
class SineParams(Validated):
    """``sine``: A sin(omega t)."""

    amplitude: float = param(math.pi / 6, lo=0.0, hi=1.5, lo_open=True, unit="rad", doc="amplitude A")
    omega: float = param(TWO_PI, lo=0.5, hi=40.0, unit="rad/s", doc="angular frequency (ignored when period > 0)")
    period: float = param(0.0, lo=0.0, hi=12.6, unit="s", doc="gait period T (0: from omega); need not be whole ticks")


@dataclass(frozen=True)
class HarmonicsParams(SineParams):
    """``harmonics``: a sine plus 2nd and 3rd harmonics, optionally chirped."""

    h2: float = param(0.3, lo=0.0, hi=1.0, doc="2nd harmonic, relative to the fundamental")
    h3: float = param(0.15, lo=0.0, hi=1.0, doc="3rd harmonic, relative to the fundamental")
    phase2: float = param(0.6, lo=-math.pi, hi=math.pi, unit="rad", doc="phase of the 2nd harmonic")
    phase3: float = param(1.9, lo=-math.pi, hi=math.pi, unit="rad", doc="phase of the 3rd harmonic")
    depth: float = param(0.0, lo=0.0, hi=0.5, doc="chirp: relative frequency swing (0: none)")
    mod_period: float = param(10.0, lo=0.5, hi=1000.0, unit="s", doc="chirp: period of the frequency swing")


@dataclass(frozen=True)
class ChirpParams(SineParams):
    """``chirp``: a sine whose frequency swings by +-depth around omega."""

    depth: float = param(0.15, lo=0.0, hi=0.5, doc="relative frequency swing")
    mod_period: float = param(10.0, lo=0.5, hi=1000.0, unit="s", doc="period of the frequency swing")


@dataclass(frozen=True)
class KneeParams(Validated):
    """``knee``: the normal-walking knee curve (assets/gait) as a 1-DOF pilot, centred on its mean."""

    speed: float = param(1.0, lo=0.2, hi=2.0, unit="m/s", doc="walking speed (picks the curve and the stride period)")
    scale: float = param(1.0, lo=0.0, hi=2.0, lo_open=True, doc="multiplies the curve")
    period: float = param(0.0, lo=0.0, hi=12.6, unit="s", doc="stride period (0: the data's, for the speed)")
    depth: float = param(0.0, lo=0.0, hi=0.5, doc="chirp: relative frequency swing (0: none)")
    mod_period: float = param(10.0, lo=0.5, hi=1000.0, unit="s", doc="chirp: period of the frequency swing")


@dataclass(frozen=True)
class StepParams(SineParams):
    """``step``: sine cycles that change amplitude and/or period once, blended C2 (a MultiPilot)."""

    amplitude2: float = param(math.pi / 4, lo=0.0, hi=1.5, lo_open=True, unit="rad", doc="amplitude after the step")
    period2: float = param(0.0, lo=0.0, hi=12.6, unit="s", doc="period after the step (0: unchanged)")
    cycles_before: int = param(5, lo=1, hi=1000, doc="gait cycles before the step")
    cycles_after: int = param(1000, lo=1, hi=100000, doc="gait cycles after the step")
    blend: float = param(0.2, lo=0.0, hi=5.0, lo_open=True, unit="s", doc="the step is blended over this time")


@dataclass(frozen=True)
class MultiParams(Validated):
    """``multi``: the Table 1 pattern (9 cycles, two switches)."""

    blend: float = param(0.2, lo=0.0, hi=5.0, lo_open=True, unit="s", doc="width of each transition")


def _build(kind: str, p: Validated):
    from .waveforms import ChirpPhase, FourierPilot, harmonics_pilot, knee_pilot

    if kind == "sine":
        return SinePilot(p.amplitude, _omega(p.omega, p.period))
    if kind == "harmonics":
        return harmonics_pilot(p.amplitude, _omega(p.omega, p.period), h2=p.h2, h3=p.h3, phase2=p.phase2, phase3=p.phase3, depth=p.depth, mod_period=p.mod_period)
    if kind == "chirp":
        return FourierPilot("chirp", [0.0], [1.0], ChirpPhase(_omega(p.omega, p.period), p.depth, p.mod_period), amplitude=p.amplitude)
    if kind == "knee":
        return knee_pilot(p.speed, scale=p.scale, period=p.period or None, depth=p.depth, mod_period=p.mod_period)
    if kind == "step":
        w1 = _omega(p.omega, p.period)
        w2 = TWO_PI / p.period2 if p.period2 > 0 else w1
        return MultiPilot(((p.amplitude, w1),) * p.cycles_before + ((p.amplitude2, w2),) * p.cycles_after, blend=p.blend)
    return MultiPilot(blend=p.blend)


PILOT_PARAMS: dict[str, type] = {
    "sine": SineParams,
    "multi": MultiParams,
    "harmonics": HarmonicsParams,
    "chirp": ChirpParams,
    "knee": KneeParams,
    "step": StepParams,
}
"""Pilot kind -> its parameters (``--set pilot.FIELD=VALUE``); ``file`` is :class:`sim.pilot_file.FilePilot`."""

PILOTS = tuple(PILOT_PARAMS) + ("file",)


def make_pilot(kind: str, **kwargs):
    """A pilot by name and parameters, e.g. ``make_pilot("sine", period=1.0005)``, ``make_pilot("file", path=...)``.

    ``multi`` also takes :class:`MultiPilot`'s own arguments (``cycles=...``).
    """
    if kind == "file":
        from .pilot_file import FilePilot

        if set(kwargs) != {"path"}:
            raise ParameterError("pilot", kwargs, "file takes exactly path=...")
        return FilePilot(kwargs["path"])
    if kind == "multi" and set(kwargs) - {"blend"}:
        return MultiPilot(**kwargs)
    if kind not in PILOT_PARAMS:
        raise ParameterError("pilot", kind, "one of " + ", ".join(repr(p) for p in PILOTS))
    if kind in ("sine", "chirp", "harmonics", "step") and kwargs.get("period", 0.0) > 0 and "omega" in kwargs:
        raise ParameterError("pilot.period", kwargs["period"], "given alone: pilot.omega and pilot.period name the same thing")
    return _build(kind, PILOT_PARAMS[kind](**kwargs))


def pilot_from_settings(kind: str, items: dict[str, str]):
    """A pilot from ``--set pilot.FIELD=VALUE`` strings (values parsed by the field's kind)."""
    if kind not in PILOT_PARAMS:
        raise ParameterError("pilot", kind, "one of " + ", ".join(repr(p) for p in PILOT_PARAMS) + " (or --pilot-file)")
    fields = dict(spec(PILOT_PARAMS[kind]))
    kw = {}
    for name, raw in items.items():
        if name not in fields:
            raise ParameterError(f"pilot.{name}", raw, f"a field of the {kind} pilot: " + ", ".join(fields))
        k = fields[name]["kind"]
        try:
            kw[name] = k(raw) if k is not bool else raw.lower() in ("1", "true", "yes")
        except ValueError:
            raise ParameterError(f"pilot.{name}", raw, f"a {k.__name__}") from None
    return make_pilot(kind, **kw)


def split_pilot_settings(items: list[str]) -> tuple[dict[str, str], list[str]]:
    """``--set`` items -> ({field: raw value} of the ``pilot.`` ones, the others unchanged)."""
    mine, rest = {}, []
    for item in items:
        key, sep, raw = item.partition("=")
        if key.strip().startswith("pilot.") and sep:
            mine[key.strip()[len("pilot."):]] = raw.strip()
        else:
            rest.append(item)
    return mine, rest

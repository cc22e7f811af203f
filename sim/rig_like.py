"""The "rig-like" simulated plant of the live console, and the live simulation knobs.

With the paper's light aluminium bar and ideal sensors SAC already tracks the
pilot to ~3e-5 rad (docs/PAPER.md), so on screen MIP and SAC look the same.  A lab
rig differs in five ways, each modelled here with a stated value and source:

==================  ==========================  ==============================================
quantity            value                        where it comes from
==================  ==========================  ==============================================
link inertia J      0.457 kg·m² about the knee  Winter, *Biomechanics and Motor Control of
                                                 Human Movement* (4th ed. 2009), Table 4.1,
                                                 "leg and foot" segment of a 75 kg, 1.75 m
                                                 adult: mass 0.061 M = 4.58 kg, length
                                                 0.246 H = 0.43 m, radius of gyration about the
                                                 proximal end 0.735 L = 0.316 m
mass m, CoM l       4.58 kg, 0.261 m            same table: CoM at 0.606 L from the knee
friction B          0.5 N·m·s/rad               assumed: a geared knee actuator's viscous
                                                 friction (10x the paper's bar); not measured
encoder             14 bits (16384 counts/rev)  typical absolute joint encoder (e.g. AS5048A,
                                                 RLS AksIM-2 14-bit variants)
velocity noise      0.02 rad/s std              assumed: 14-bit angle differentiated at 1 kHz
                                                 and low-pass filtered (~20 Hz) leaves ~0.02
interaction torque  0.05 N·m std                assumed: strain-gauge cuff/torque sensor of
  noise                                          ~50 N·m full scale at ~0.1 % FS noise
delay               1 tick (1 ms at 1 kHz)      CAN at 1 Mbit/s: command + state frames and
                                                 the driver's filter ~ one control period
torque limit        25 N·m                      assumed actuator peak (sized ~1.7x the peak of
                                                 gravity + inertia torque of a pi/6, 1 Hz swing)
coupling k_c, k_b   100 N·m/rad, 10 N·m·s/rad   the paper's values, kept
==================  ==========================  ==============================================

The paper's light link (``preset="paper"``: 0.3 x 0.03 x 0.03 m aluminium bar,
ideal sensors) stays available.

:class:`LivePilot` is a sine pilot whose amplitude and frequency an operator
may change during a trial: the change is blended in over ``ramp`` seconds by a
quintic smoothstep with the phase integrated, so theta_h stays C2 (no jump in
the pilot's angle or velocity, hence none in the interaction torque).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from backend.params import ParameterError, Validated, param

from .leg import LegParams
from .plant import SensorParams

__all__ = ["RIG_LIKE_LEG", "RIG_LIKE_SENSORS", "PRESETS", "SimLive", "LivePilot", "preset"]

RIG_LIKE_LEG = LegParams(J=0.457, B=0.5, m=4.58, l=0.261, g=9.81, length=0.43, k_c=100.0, k_b=10.0)
"""Human-scale shank + foot (Winter 2009, Table 4.1, 75 kg / 1.75 m adult)."""

RIG_LIKE_SENSORS = SensorParams(
    encoder_counts=16384, velocity_noise=0.02, torque_noise=0.05, delay_ticks=1, torque_limit=25.0, seed=1
)
"""14-bit encoder, filtered velocity noise, torque-sensor noise, one tick of delay, 25 N·m actuator."""

PRESETS: dict[str, tuple[LegParams, SensorParams]] = {
    "rig_like": (RIG_LIKE_LEG, RIG_LIKE_SENSORS),
    "paper": (LegParams(), SensorParams()),
}


def preset(name: str) -> tuple[LegParams, SensorParams]:
    """(leg, sensors) of a named preset: ``rig_like`` (default of the console) or ``paper``."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ParameterError("preset", name, "one of " + ", ".join(repr(p) for p in PRESETS)) from None


@dataclass(frozen=True)
class SimLive(Validated):
    """Simulation knobs the operator may turn during a trial (sliders, ``PUT /api/sim``)."""

    k_c: float = param(100.0, lo=0.0, hi=1000.0, unit="N·m/rad", doc="pilot coupling stiffness k_c (eq. 13)", live=True)
    k_b: float = param(10.0, lo=0.0, hi=100.0, unit="N·m·s/rad", doc="pilot coupling damping k_b (eq. 13)", live=True)
    model_error: float = param(
        0.0, lo=0.0, hi=0.5, doc="model error e: J_hat = (1 - e) J, B_hat = (1 - e) B (as sim.scenarios); applied at trial start", live=True
    )
    amplitude: float = param(math.pi / 6, lo=0.05, hi=1.2, unit="rad", doc="pilot amplitude (sine pilot)", live=True)
    omega: float = param(2 * math.pi, lo=0.5, hi=20.0, unit="rad/s", doc="pilot angular frequency (sine pilot)", live=True)


def _smooth(s: float) -> tuple[float, float, float]:
    """Quintic smoothstep S, dS/ds and its integral on [0, 1]."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.5 + (s - 1.0)
    s2 = s * s
    return s2 * s * (10.0 - 15.0 * s + 6.0 * s2), 30.0 * s2 * (1.0 - s) ** 2, s2 * s2 * (2.5 - 3.0 * s + s2)


class LivePilot:
    """theta_h = A(t) sin(phi(t)) with A and omega changeable at run time, C2-smooth.

    Args:
        amplitude: initial amplitude (rad).
        omega: initial angular frequency (rad/s).
        ramp: seconds over which a change is blended in.
    """

    name = "sine"

    def __init__(self, amplitude: float = math.pi / 6, omega: float = 2 * math.pi, *, ramp: float = 1.0) -> None:
        SimLive(amplitude=amplitude, omega=omega)  # validates
        self.ramp = float(ramp)
        self._ta, self._phia = 0.0, 0.0
        self._A0 = self._A1 = float(amplitude)
        self._w0 = self._w1 = float(omega)

    @property
    def amplitude(self) -> float:
        return self._A1

    @property
    def omega(self) -> float:
        return self._w1

    def _at(self, t: float) -> tuple[float, float, float, float]:
        """(A, dA/dt, phi, omega) at t >= the last change."""
        T = self.ramp
        s = (t - self._ta) / T
        S, dS, iS = _smooth(s)
        dw = self._w1 - self._w0
        A = self._A0 + (self._A1 - self._A0) * S
        dA = (self._A1 - self._A0) * dS / T
        w = self._w0 + dw * S
        if s < 1.0:
            phi = self._phia + self._w0 * (t - self._ta) + dw * T * iS
        else:
            phi = self._phia + self._w0 * T + dw * T * 0.5 + self._w1 * (t - self._ta - T)
        return A, dA, phi, w

    def set(self, t: float, *, amplitude: float | None = None, omega: float | None = None) -> None:
        """Blend toward new values, starting at plant time ``t``."""
        A, _, phi, w = self._at(t)
        SimLive(amplitude=self._A1 if amplitude is None else amplitude, omega=self._w1 if omega is None else omega)
        self._ta, self._phia, self._A0, self._w0 = t, phi, A, w
        if amplitude is not None:
            self._A1 = float(amplitude)
        if omega is not None:
            self._w1 = float(omega)

    def __call__(self, t: float) -> tuple[float, float]:
        A, dA, phi, w = self._at(t)
        s, c = math.sin(phi), math.cos(phi)
        return A * s, dA * s + A * w * c

    def phase(self, t: float) -> float:
        return self._at(t)[2]

    def describe(self) -> dict:
        return {"kind": "sine", "amplitude": self._A1, "omega": self._w1, "live": True, "ramp": self.ramp}

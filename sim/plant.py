"""SimPlant: the leg of eq. 8, its pilot (eq. 13) and a sensor model, behind the Plant interface."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from backend.params import ParameterError, Validated, param
from backend.types import Command, PlantState

from .leg import LegParams, rk4_step
from .pilots import MultiPilot, SinePilot
from .sensing import GaitEventSensor

__all__ = ["SensorParams", "SimPlant", "TrueState", "check_timing", "delayed"]


def delayed(line: deque, state: PlantState, ticks: int) -> PlantState:
    """The measurement ``ticks`` control periods old (the newest before ``ticks`` have passed)."""
    if ticks == 0:
        return state
    line.append(state)
    if len(line) > ticks:
        return line.popleft()
    return line[0]


def check_timing(owner: str, dt: float, substeps: int) -> None:
    """Refuse a control period or an RK4 sub-step count a simulated plant cannot honour."""
    if not (isinstance(dt, (int, float)) and 1e-4 <= dt <= 0.02):
        raise ParameterError(f"{owner}.dt", dt, "in [0.0001, 0.02] s")
    if not (isinstance(substeps, int) and 1 <= substeps <= 100):
        raise ParameterError(f"{owner}.substeps", substeps, "an integer in [1, 100]")


@dataclass(frozen=True)
class SensorParams(Validated):
    """What the controller sees of the simulated leg.  Defaults: ideal sensors."""

    encoder_counts: int = param(0, lo=0, hi=1 << 24, doc="encoder counts per revolution (0: ideal angle)")
    velocity_noise: float = param(0.0, lo=0.0, hi=10.0, unit="rad/s", doc="std of white noise on the measured velocity")
    torque_noise: float = param(0.0, lo=0.0, hi=10.0, unit="N·m", doc="std of white noise on the measured interaction torque")
    delay_ticks: int = param(0, lo=0, hi=20, doc="measurement delay in control ticks (bus + filtering)")
    torque_limit: float = param(0.0, lo=0.0, hi=1000.0, unit="N·m", doc="actuator saturation |tau| (0: none); saturated ticks are counted")
    seed: int = param(0, lo=0, hi=2**31 - 1, doc="noise seed (also of the gait-event draws, sim.sensing)")
    event_delay: float = param(0.0, lo=0.0, hi=0.2, unit="s", doc="heel-strike reports come this late (sim.sensing)")
    event_jitter: float = param(0.0, lo=0.0, hi=0.2, unit="s", doc="plus a uniform late-only delay in [0, event_jitter] per heel strike")
    event_miss: float = param(0.0, lo=0.0, hi=0.5, doc="probability that a heel strike is not reported")
    event_spurious: float = param(0.0, lo=0.0, hi=0.5, doc="probability per heel strike of one false report 15-85 % of a cycle later")


@dataclass(slots=True)
class TrueState:
    """Ground truth of the last read (for metrics; a rig has no such thing)."""

    t: float
    theta: float
    dtheta: float
    theta_h: float
    dtheta_h: float
    tau_h: float


class SimPlant:
    """The simulated 1-DOF leg with its pilot.

    ``read(t, dt)`` integrates eq. 8 from the plant's time to ``t`` with the last
    written torque held (zero-order hold) in ``substeps`` RK4 steps per tick, then
    returns what the sensors report.  The exoskeleton starts strapped to the
    pilot: theta(0) = theta_h(0), dtheta(0) = dtheta_h(0).

    Args:
        pilot: a pilot trajectory (sim.pilots).
        leg: physical parameters (default: the paper's aluminium bar).
        sensors: sensor model (default: ideal).
        dt: control period (s).
        substeps: RK4 steps per control period.
    """

    def __init__(
        self,
        pilot: SinePilot | MultiPilot | None = None,
        leg: LegParams | None = None,
        sensors: SensorParams | None = None,
        *,
        dt: float = 1e-3,
        substeps: int = 1,
    ) -> None:
        check_timing("SimPlant", dt, substeps)
        self.pilot = pilot if pilot is not None else SinePilot()
        self.leg = leg if leg is not None else LegParams()
        self.sensors = sensors if sensors is not None else SensorParams()
        self.dt = float(dt)
        self.substeps = substeps
        self.saturated_ticks = 0
        self.start()

    # -- Plant interface -------------------------------------------------
    def start(self) -> None:
        th, dth = self.pilot(0.0)
        self._t = 0.0
        self._theta, self._dtheta = th, dth
        self._tau = 0.0
        self._events = GaitEventSensor.from_sensors(self.sensors)
        self._events.reset(0.0, self.pilot.phase(0.0))
        self._rng = np.random.default_rng(self.sensors.seed)
        self._delay: deque[PlantState] = deque()
        self.saturated_ticks = 0
        self.truth = TrueState(0.0, th, dth, th, dth, 0.0)
        s = self.sensors
        self._pilot_end = [0.0, 0.0]
        self._ideal = not (s.encoder_counts or s.velocity_noise or s.torque_noise or s.delay_ticks)

    def read(self, t: float, dt: float) -> PlantState:
        if t > self._t:
            n = max(1, round((t - self._t) / self.dt)) * self.substeps
            h = (t - self._t) / n
            x, v, tt = self._theta, self._dtheta, self._t
            end = self._pilot_end
            for i in range(n):
                x, v = rk4_step(self.leg, tt, x, v, self._tau, h, self.pilot, end)
                tt = self._t + (i + 1) * h
            self._theta, self._dtheta, self._t = x, v, t
            return self._measure(end[0], end[1])
        return self._measure(*self.pilot(self._t))

    def write(self, cmd: Command) -> None:
        tau = float(cmd.tau) if cmd.enable else 0.0
        lim = self.sensors.torque_limit
        if lim > 0.0 and abs(tau) > lim:
            tau = math.copysign(lim, tau)
            self.saturated_ticks += 1
        self._tau = tau

    def stop(self) -> None:
        self._tau = 0.0

    # -- sensors ---------------------------------------------------------
    def _measure(self, xh: float, vh: float) -> PlantState:
        """What the sensors report, given the pilot's sample (theta_h, dtheta_h) at the plant's time."""
        t, x, v = self._t, self._theta, self._dtheta
        leg = self.leg
        tau_h = leg.k_c * (xh - x) + leg.k_b * (vh - v)
        tr = self.truth
        tr.t, tr.theta, tr.dtheta, tr.theta_h, tr.dtheta_h, tr.tau_h = t, x, v, xh, vh, tau_h
        # gait events: the pilot's own phase crossing a multiple of 2 pi, as a plantar sensor reports it
        event = self._events.update(t, self.pilot.phase(t))
        s = self.sensors
        if self._ideal:
            return PlantState(t, x, v, xh, vh, tau_h, event)
        if s.encoder_counts:
            q = 2.0 * math.pi / s.encoder_counts
            x = round(x / q) * q
        if s.velocity_noise:
            v = v + s.velocity_noise * float(self._rng.standard_normal())
        if s.torque_noise:
            tau_h = tau_h + s.torque_noise * float(self._rng.standard_normal())
        return delayed(self._delay, PlantState(t=t, theta=x, dtheta=v, theta_h=xh, dtheta_h=vh, tau_h=tau_h, gait_event=event), s.delay_ticks)

    def describe(self) -> dict:
        return {
            "leg": self.leg.to_dict(),
            "sensors": self.sensors.to_dict(),
            "pilot": self.pilot.describe(),
            "dt": self.dt,
            "substeps": self.substeps,
            "integrator": "RK4, torque held over the control period",
        }

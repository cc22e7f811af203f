"""SimPlant: any simulated leg (eq. 8, eq. 9, chains of them), its pilot (eq. 13) and a sensor model, behind the Plant interface.

One plant for every leg: the dynamics object (:mod:`sim.dynamics`) steps the
state, the plant does the rest -- time, zero-order hold, saturation, the pilot
coupling, the sensors, the delay line, gait events, the ground truth.  A 1-DOF
leg reports floats; a leg of N > 1 joints reports arrays of shape (N,), in
joint order.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.params import ParameterError, Validated, param
from backend.types import Command, PlantState

from . import dynamics as _dyn
from .leg import LegParams
from .leg import rk4_step as _rk4_one_dof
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
    event_delay: float = param(0.0, lo=0.0, hi=0.2, unit="s", doc="heel-strike reports come this late (sim.sensing; rhythmic pilots)")
    event_jitter: float = param(0.0, lo=0.0, hi=0.2, unit="s", doc="plus a uniform late-only delay in [0, event_jitter] per heel strike")
    event_miss: float = param(0.0, lo=0.0, hi=0.5, doc="probability that a heel strike is not reported")
    event_spurious: float = param(0.0, lo=0.0, hi=0.5, doc="probability per heel strike of one false report 15-85 % of a cycle later")


@dataclass(slots=True)
class TrueState:
    """Ground truth of the last read (for metrics; a rig has no such thing).  Joint order; floats for N = 1."""

    t: float
    theta: Any
    dtheta: Any
    theta_h: Any
    dtheta_h: Any
    tau_h: Any
    stance: bool = False


def _dynamics_for(leg):
    """The dynamics of a parameter set: LegParams -> eq. 8, TwoLinkParams -> the two-link chain."""
    from backend.control.two_link_model import TwoLinkParams

    if isinstance(leg, TwoLinkParams):
        return _dyn.TWO_LINK
    return _dyn.ONE_DOF


class SimPlant:
    """A simulated leg with its pilot, behind the Plant interface.

    ``read(t, dt)`` integrates from the plant's time to ``t`` with the last
    written torque held (zero-order hold) in ``substeps`` RK4 steps per tick,
    then returns what the sensors report.  The exoskeleton starts strapped to
    the pilot.  States and torques at the interface are in joint coordinates.

    Args:
        pilot: the pilot (sim.pilots for the 1-DOF leg, sim.gait / sim.bilateral
            for walking legs); default: the dynamics' own.
        leg: physical parameters (default: the paper's aluminium bar, or
            ``TwoLinkParams()`` for a chain dynamics).
        sensors: sensor model (default: ideal).
        dt: control period (s).
        substeps: RK4 steps per control period.
        dynamics: a :mod:`sim.dynamics` object (default: from the type of ``leg``).
    """

    def __init__(
        self,
        pilot=None,
        leg=None,
        sensors: SensorParams | None = None,
        *,
        dt: float = 1e-3,
        substeps: int = 1,
        dynamics=None,
    ) -> None:
        check_timing(type(self).__name__ if dynamics is None or dynamics.n == 1 else "SimPlant", dt, substeps)
        if dynamics is None:
            dynamics = _dynamics_for(leg)
        if leg is None:
            if dynamics.n == 1:
                leg = LegParams()
            else:
                from backend.control.two_link_model import TwoLinkParams

                leg = TwoLinkParams()
        self.dynamics = dynamics
        self.n_joints = dynamics.n
        self.pilot = pilot if pilot is not None else dynamics.default_pilot()
        self.leg = leg
        self.sensors = sensors if sensors is not None else SensorParams()
        self.dt = float(dt)
        self.substeps = substeps
        self.saturated_ticks = 0
        self.start()

    # -- Plant interface -------------------------------------------------
    def start(self) -> None:
        dyn = self.dynamics
        self._t = 0.0
        self._q, self._dq = dyn.initial(self.pilot)
        n = self.n_joints
        self._tau = 0.0 if n == 1 else dyn.model_tau((0.0,) * n)
        self._cycle = 0
        self._events = GaitEventSensor.from_sensors(self.sensors)
        self._rhythmic = self._sample = None  # a pilot without feet (``contact``) and its bound __call__
        if not hasattr(self.pilot, "contact"):
            self._events.reset(0.0, self.pilot.phase(0.0))
            self._rhythmic = self.pilot
            self._sample = self.pilot.__call__
        self._first = True
        self._stance = False
        self._rng = np.random.default_rng(self.sensors.seed)
        self._delay: deque[PlantState] = deque()
        self.saturated_ticks = 0
        xh, vh = dyn.pilot_at(self.pilot, 0.0, None)
        if n == 1:
            self.truth = TrueState(0.0, xh, vh, xh, vh, 0.0)
        else:
            self.truth = TrueState(0.0, np.array(xh), np.array(vh), np.array(xh), np.array(vh), np.zeros(n))
        s = self.sensors
        self._pilot_end = [0.0, 0.0]
        self._end_t: float | None = None  # time of the sample in _pilot_end (None: not to be reused)
        self._ideal = not (s.encoder_counts or s.velocity_noise or s.torque_noise or s.delay_ticks)

    def read(self, t: float, dt: float) -> PlantState:
        end = None
        dyn = self.dynamics
        one_dof = dyn is _dyn.ONE_DOF
        t0 = self._t
        if t > t0:
            n = max(1, round((t - t0) / self.dt)) * self.substeps
            h = (t - t0) / n
            q, dq = self._q, self._dq
            # eq. 8: sim.leg.rk4_step itself (what ONE_DOF.step calls), one call a step fewer
            step, leg, tau, pilot = (_rk4_one_dof if one_dof else dyn.step), self.leg, self._tau, self.pilot
            end = self._pilot_end
            if n == 1 and one_dof:
                if pilot is self._rhythmic and pilot is not None:
                    pilot = self._sample  # its bound __call__: ~50 ns a call less than calling the instance
                # the pilot's sample at t0 is the last step's end sample when that step ended at t0 exactly
                q, dq = step(leg, t0, q, dq, tau, h, pilot, end, end if self._end_t == t0 else None)
                self._end_t = t0 + h
            else:
                self._end_t = None
                for i in range(n):
                    q, dq = step(leg, t0 + i * h, q, dq, tau, h, pilot, end)
            self._q, self._dq, self._t = q, dq, t
        if one_dof and end is not None:  # ONE_DOF.pilot_at: the last RK4 stage sampled the pilot at t already
            return self._measure(end[0], end[1])
        xh, vh = dyn.pilot_at(self.pilot, self._t, end)
        return self._measure(xh, vh)

    def write(self, cmd: Command) -> None:
        lim = self.sensors.torque_limit
        if self.n_joints == 1:
            tau = float(cmd.tau) if cmd.enable else 0.0
            if lim > 0.0 and abs(tau) > lim:
                tau = math.copysign(lim, tau)
                self.saturated_ticks += 1
            self._tau = tau
            return
        n = self.n_joints
        if not cmd.enable:
            self._tau = self.dynamics.model_tau((0.0,) * n)
            return
        tau = cmd.tau
        taus = (float(tau),) * n if isinstance(tau, (int, float)) else tuple(np.asarray(tau, dtype=float).tolist())
        if lim > 0.0 and any(abs(x) > lim for x in taus):
            taus = tuple(min(lim, max(-lim, x)) for x in taus)
            self.saturated_ticks += 1
        self._tau = self.dynamics.model_tau(taus)

    def stop(self) -> None:
        self._tau = 0.0 if self.n_joints == 1 else self.dynamics.model_tau((0.0,) * self.n_joints)

    # -- gait events: reported here and only here -------------------------
    def _gait(self, t: float) -> tuple[int, bool]:
        """(gait_event, stance) at ``t``: THE place a plant reports gait events.

        A walking pilot (``contact``) raises the event on the tick its foot
        touches down (swing -> stance) and on the first tick; a rhythmic pilot
        on its own phase crossing a multiple of 2 pi (the plantar sensor of the
        1-DOF rig).  A gait-event sensor model (delay, jitter, missed or
        spurious events) wraps this one call.
        """
        pilot = self.pilot
        if pilot is self._rhythmic:  # the 1-DOF rig's case, without looking for ``contact`` every tick
            return self._events.update(t, pilot.phase(t)), False
        contact = getattr(pilot, "contact", None)
        if contact is not None:
            stance = contact(t)
            event = 1 if (self._first or (stance and not self._stance)) else 0
            self._first = False
            self._stance = stance
            return event, stance
        # the pilot's own phase crossing a multiple of 2 pi, as a plantar sensor reports it (sim.sensing)
        return self._events.update(t, pilot.phase(t)), False

    def _contacts(self, t: float, stance: bool) -> tuple | None:
        """Each joint's own foot contact for a pilot with several feet (``contacts(t)``, one per chain), else None."""
        contacts = getattr(self.pilot, "contacts", None)
        if contacts is None:
            return None
        per_chain = contacts(t)
        k = self.n_joints // len(per_chain)
        return tuple(c for c in per_chain for _ in range(k))

    # -- sensors ---------------------------------------------------------
    def _measure(self, xh, vh) -> PlantState:
        """What the sensors report, given the pilot's sample (theta_h, dtheta_h) at the plant's time."""
        if self.n_joints != 1:
            return self._measure_joints(xh, vh)
        t, x, v = self._t, self._q, self._dq
        leg = self.leg
        tau_h = leg.k_c * (xh - x) + leg.k_b * (vh - v)
        tr = self.truth
        tr.t, tr.theta, tr.dtheta, tr.theta_h, tr.dtheta_h, tr.tau_h = t, x, v, xh, vh, tau_h
        pilot = self.pilot
        if pilot is self._rhythmic:  # _gait's first case, inline: the 1-DOF rig's plantar sensor
            event, stance = self._events.update(t, pilot.phase(t)), False
        else:
            event, stance = self._gait(t)
        if self._ideal:
            return PlantState(t, x, v, xh, vh, tau_h, event, stance)
        s = self.sensors
        if s.encoder_counts:
            q = 2.0 * math.pi / s.encoder_counts
            x = round(x / q) * q
        if s.velocity_noise:
            v = v + s.velocity_noise * float(self._rng.standard_normal())
        if s.torque_noise:
            tau_h = tau_h + s.torque_noise * float(self._rng.standard_normal())
        return delayed(self._delay, PlantState(t=t, theta=x, dtheta=v, theta_h=xh, dtheta_h=vh, tau_h=tau_h, gait_event=event, stance=stance), s.delay_ticks)

    def _measure_joints(self, xh: tuple, vh: tuple) -> PlantState:
        t = self._t
        xs, vs = self.dynamics.joint(self._q, self._dq)
        kc, kb = self.leg.k_c, self.leg.k_b
        x, v = np.array(xs), np.array(vs)
        xh_a, vh_a = np.array(xh), np.array(vh)
        tau_h = np.array([kc * (a - b) + kb * (c - d) for a, b, c, d in zip(xh, xs, vh, vs)])
        event, stance = self._gait(t)
        tr = self.truth
        tr.t, tr.theta, tr.dtheta, tr.theta_h, tr.dtheta_h, tr.tau_h, tr.stance = t, x, v, xh_a, vh_a, tau_h, stance
        s = self.sensors
        n = self.n_joints
        xm, vm, taum = x, v, tau_h
        if s.encoder_counts:
            qz = 2.0 * math.pi / s.encoder_counts
            xm = np.round(x / qz) * qz
        if s.velocity_noise:
            vm = v + s.velocity_noise * self._rng.standard_normal(n)
        if s.torque_noise:
            taum = tau_h + s.torque_noise * self._rng.standard_normal(n)
        state = PlantState(t=t, theta=xm, dtheta=vm, theta_h=xh_a, dtheta_h=vh_a, tau_h=taum, gait_event=event, stance=stance, contact=self._contacts(t, stance))
        return delayed(self._delay, state, s.delay_ticks)

    def energy(self) -> float:
        """Mechanical energy of the exoskeleton leg now (J)."""
        return self.dynamics.energy(self.leg, self._q, self._dq)

    def describe(self) -> dict:
        return {
            "leg": self.leg.to_dict(),
            "sensors": self.sensors.to_dict(),
            "pilot": self.pilot.describe(),
            "dt": self.dt,
            "substeps": self.substeps,
            "integrator": "RK4, torque held over the control period",
            **({"coordinates": self.dynamics.coordinates} if self.n_joints > 1 else {}),
        }

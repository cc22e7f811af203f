"""Limits, the e-stop latch and the fault latch: the last word before ``plant.write``.

Any fault ends in the same safe state: zero torque, drive disabled, latched
until an explicit :meth:`Safety.reset`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import Validated, param
from .types import ZERO_COMMAND, Command, PlantState, STATUS_OK

__all__ = ["SafetyLimits", "Safety", "FAULT_CODES"]

# Stable numeric codes for telemetry (the ring and the .rrd store the code; the text goes to the log).
FAULT_CODES = {
    None: 0,
    "estop": 1,
    "torque_limit": 2,
    "velocity_limit": 3,
    "position_limit": 4,
    "nonfinite": 5,
    "plant_fault": 6,
    "heartbeat_lost": 7,
    "overrun": 8,
    "plant_status": 9,
    "controller_error": 10,
    # CAN rig (backend.can_rig): the first word of a CanFault's reason
    "can_watchdog": 11,
    "can_integrity": 12,
    "can_bus_error": 13,
    "can_heartbeat_lost": 14,
    "can_rig_fault": 15,
    "can_estop": 16,
    "can_send_error": 17,
    "can_torque_range": 18,
    "can_no_rig": 19,
    "can_reject_rate": 20,
    "can_session": 21,
}


@dataclass(frozen=True)
class SafetyLimits(Validated):
    """Hard limits; exceeding one latches a fault."""

    torque_max: float = param(50.0, lo=0.0, hi=500.0, lo_open=True, unit="N·m", doc="|tau| above this is a fault (after saturation)")
    torque_saturate: bool = param(True, doc="saturate |tau| to torque_max, counting each saturated tick, instead of faulting")
    velocity_max: float = param(20.0, lo=0.0, hi=100.0, lo_open=True, unit="rad/s", doc="|dtheta| above this is a fault")
    position_min: float = param(-2.5, lo=-math.pi, hi=math.pi, unit="rad", doc="theta below this is a fault")
    position_max: float = param(2.5, lo=-math.pi, hi=math.pi, unit="rad", doc="theta above this is a fault")

    def _check(self) -> None:
        from .params import ParameterError

        if self.position_min >= self.position_max:
            raise ParameterError("SafetyLimits.position_min", self.position_min, f"below position_max = {self.position_max:g} rad")


class Safety:
    """Checks every command.  Not thread-safe except :meth:`estop`, which only sets a flag."""

    def __init__(self, limits: SafetyLimits | None = None) -> None:
        self.limits = limits if limits is not None else SafetyLimits()
        self.fault: str | None = None
        """Latched fault reason (None while healthy)."""
        self.fault_detail: str = ""
        self.saturated_ticks = 0
        self._estop_request = False

    @property
    def fault_code(self) -> int:
        return FAULT_CODES.get(self.fault, 99)

    def estop(self) -> None:
        """Request an e-stop (any thread); it latches on the next tick."""
        self._estop_request = True

    def trip(self, reason: str, detail: str = "") -> None:
        """Latch a fault now (the first reason wins)."""
        if self.fault is None:
            self.fault = reason
            self.fault_detail = detail

    def reset(self) -> bool:
        """Clear the latch; returns False if the e-stop request is still pending."""
        self._estop_request = False
        self.fault = None
        self.fault_detail = ""
        return True

    def check(self, state: PlantState, cmd: Command) -> Command:
        """The command to write: ``cmd`` itself, saturated, or the zero command."""
        if self._estop_request:
            self._estop_request = False
            self.trip("estop", "operator e-stop")
        if self.fault is not None:
            return ZERO_COMMAND
        lim = self.limits
        if state.status != STATUS_OK:
            self.trip("plant_status", f"plant status bits 0x{state.status:x}")
            return ZERO_COMMAND
        tau = cmd.tau
        scalar = isinstance(tau, float)
        if scalar:  # the 1-DOF common case first
            th, dth = state.theta, state.dtheta
            if (
                -lim.torque_max <= tau <= lim.torque_max
                and lim.position_min <= th <= lim.position_max
                and -lim.velocity_max <= dth <= lim.velocity_max
            ):
                return cmd  # NaN fails every comparison, so it never takes this path
        # per-joint checks on Python floats: numpy on 2-element arrays costs ~20 us a tick
        taus = (tau,) if scalar else np.asarray(tau, dtype=float).tolist()
        ths = (state.theta,) if scalar else np.asarray(state.theta, dtype=float).tolist()
        dths = (state.dtheta,) if scalar else np.asarray(state.dtheta, dtype=float).tolist()
        isfinite = math.isfinite
        if not (all(map(isfinite, taus)) and all(map(isfinite, ths)) and all(map(isfinite, dths))):
            self.trip("nonfinite", f"tau={tau!r} theta={state.theta!r} dtheta={state.dtheta!r}")
            return ZERO_COMMAND
        for th in ths:
            if th < lim.position_min or th > lim.position_max:
                self.trip("position_limit", f"theta={th:.3f} rad outside [{lim.position_min:g}, {lim.position_max:g}]")
                return ZERO_COMMAND
        vmax = max(map(abs, dths))
        if vmax > lim.velocity_max:
            self.trip("velocity_limit", f"|dtheta|={vmax:.2f} rad/s > {lim.velocity_max:g}")
            return ZERO_COMMAND
        tmax = max(map(abs, taus))
        if tmax > lim.torque_max:
            if not lim.torque_saturate:
                self.trip("torque_limit", f"|tau|={tmax:.2f} N·m > {lim.torque_max:g}")
                return ZERO_COMMAND
            self.saturated_ticks += 1
            clipped = [min(lim.torque_max, max(-lim.torque_max, x)) for x in taus]
            tau = clipped[0] if scalar else np.array(clipped)
            return Command(tau=tau, tau_hat_h=cmd.tau_hat_h, tau_c=cmd.tau_c, enable=cmd.enable)
        return cmd

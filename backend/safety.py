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


def _maxabs(x) -> float:
    return abs(x) if isinstance(x, float) else float(np.max(np.abs(x)))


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
        if isinstance(tau, float):
            th, dth = state.theta, state.dtheta
            if not (math.isfinite(tau) and math.isfinite(th) and math.isfinite(dth)):
                self.trip("nonfinite", f"tau={tau!r} theta={th!r} dtheta={dth!r}")
                return ZERO_COMMAND
            if th < lim.position_min or th > lim.position_max:
                self.trip("position_limit", f"theta={th:.3f} rad outside [{lim.position_min:g}, {lim.position_max:g}]")
                return ZERO_COMMAND
            if -lim.velocity_max <= dth <= lim.velocity_max and -lim.torque_max <= tau <= lim.torque_max:
                return cmd  # the common case, without the generic checks below
        else:
            if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(state.theta)) and np.all(np.isfinite(state.dtheta))):
                self.trip("nonfinite", f"tau={tau!r}")
                return ZERO_COMMAND
            if np.any(state.theta < lim.position_min) or np.any(state.theta > lim.position_max):
                self.trip("position_limit", f"theta={state.theta!r} rad")
                return ZERO_COMMAND
        if _maxabs(state.dtheta) > lim.velocity_max:
            self.trip("velocity_limit", f"|dtheta|={_maxabs(state.dtheta):.2f} rad/s > {lim.velocity_max:g}")
            return ZERO_COMMAND
        if _maxabs(tau) > lim.torque_max:
            if not lim.torque_saturate:
                self.trip("torque_limit", f"|tau|={_maxabs(tau):.2f} N·m > {lim.torque_max:g}")
                return ZERO_COMMAND
            self.saturated_ticks += 1
            tau = np.clip(tau, -lim.torque_max, lim.torque_max)
            if isinstance(cmd.tau, float):
                tau = float(tau)
            return Command(tau=tau, tau_hat_h=cmd.tau_hat_h, tau_c=cmd.tau_c, enable=cmd.enable)
        return cmd

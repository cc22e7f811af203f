"""Names shared by the CAN plant's parts: host states, fault reasons, the newest joint frame."""

from __future__ import annotations

from dataclasses import dataclass

from ..plant import PlantFault

__all__ = ["HOST_STATE", "FAULT_PREFIXES", "CanFault"]

# HostHeartbeat / RigHeartbeat State values (VAL_ tables of the DBC)
HOST_STATE = {"boot": 0, "ready": 1, "running": 2, "fault": 3, "stopped": 4}

# The stable first word of every PlantFault reason raised here (see backend.safety.FAULT_CODES).
FAULT_PREFIXES = (
    "can_watchdog",
    "can_integrity",
    "can_bus_error",
    "can_heartbeat_lost",
    "can_rig_fault",
    "can_estop",
    "can_send_error",
    "can_torque_range",
    "can_no_rig",
)


class CanFault(PlantFault):
    """A PlantFault from the CAN rig; ``name`` is the reason's first word (a key of backend.safety.FAULT_CODES)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason, name=reason.split(":", 1)[0])



@dataclass(frozen=True, slots=True)
class _Joint:
    seq: int
    angle: float
    velocity: float
    tau_h: float
    status: int

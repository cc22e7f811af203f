"""Names shared by the CAN plant's parts: host states, fault reasons, the newest joint frame."""

from __future__ import annotations

from dataclasses import dataclass

from ..plant import PlantFault

__all__ = ["HOST_STATE", "FAULT_PREFIXES", "CanFault", "RIG_FAULT", "REJECT_GROUPS", "group_rejects"]

# HostHeartbeat / RigHeartbeat State values (VAL_ tables of the DBC); "reset" only from the host
HOST_STATE = {"boot": 0, "ready": 1, "running": 2, "fault": 3, "stopped": 4, "reset": 5}

# RigHeartbeat.FaultCode: why the rig latched its drive off (until an authenticated Reset or Boot)
RIG_FAULT = {"none": 0, "command_timeout": 1, "host_heartbeat_lost": 2, "estop": 3, "invalid_command": 4, "host_fault": 5, "integrity": 6}

# The reject kinds by group, as /api/status and the view show them (and RigHeartbeat carries them)
REJECT_GROUPS: dict[str, tuple[str, ...]] = {
    "auth": ("unauthenticated", "bad_mac"),
    "replay": ("replay",),
    "stale": ("stale",),
    "malformed": ("bad_dlc", "bad_checksum", "sna", "out_of_range", "repeated_counter", "counter_jump", "unexpected_id", "error_frame", "remote_frame"),
}


def group_rejects(counters: dict[str, int]) -> dict[str, int]:
    """Rejected frames by group (``auth``, ``replay``, ``stale``, ``malformed``) from per-kind counters."""
    return {g: sum(counters.get(k, 0) for k in kinds) for g, kinds in REJECT_GROUPS.items()}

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
    "can_reject_rate",
    "can_session",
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

"""What the console hands the engine process: its configuration and one trial's specification (both picklable)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["EngineConfig", "TrialSpec", "ACCEL_CUTOFF_HZ", "LEGS", "RING_JOINTS"]

ACCEL_CUTOFF_HZ = 50.0
"""Low-pass on the measured acceleration of eq. 7 in live trials (a rig filters it; see sim/rig_like.py)."""

def _legs() -> tuple[str, ...]:
    from sim.legs import LEG_NAMES

    return LEG_NAMES


LEGS: tuple[str, ...] = _legs()
"""Legs the engine can run: every leg of the registry (sim.legs): "1dof", "two-link", "bilateral"."""


def _ring_joints() -> tuple[str, ...]:
    from sim.legs import ALL_JOINTS

    return ALL_JOINTS


RING_JOINTS: tuple[str, ...] = _ring_joints()
"""The per-joint columns of the live ring: every multi-joint leg's joints (``backend.telemetry.sample_dtype``)."""


@dataclass(frozen=True)
class EngineConfig:
    """Everything the engine process needs at start (picklable)."""

    ring_name: str
    status_name: str
    rate: float = 1000.0
    heartbeat_timeout: float = 0.5
    orphan_grace: float = 3.0
    rt_priority: int = 50
    spin: float = 0.0
    status_every: int = 50
    joints: tuple = RING_JOINTS
    """Joint names of the ring's per-joint columns (``backend.telemetry.sample_dtype``)."""


@dataclass(frozen=True)
class TrialSpec:
    """One trial as the console asks for it (picklable)."""

    controller: str = "mip"
    predictor: str = "ilc"
    pilot: str = "sine"
    plant: str = "sim"
    plant_kwargs: dict = field(default_factory=dict)
    preset: str = "rig_like"
    sim: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    gain_seq: int = 0
    leg: str = "1dof"
    """A leg of the registry (sim.legs): "1dof", or a walking leg ("two-link", "bilateral") with the gait pilot."""


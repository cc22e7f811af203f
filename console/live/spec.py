"""What the console hands the engine process: its configuration and one trial's specification (both picklable)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["EngineConfig", "TrialSpec", "ACCEL_CUTOFF_HZ", "LEGS"]

ACCEL_CUTOFF_HZ = 50.0
"""Low-pass on the measured acceleration of eq. 7 in live trials (a rig filters it; see sim/rig_like.py)."""

LEGS = ("1dof", "two-link")
"""Legs the engine can run: the 1-DOF knee (sim.scenarios) and the HUALEX two-link leg (sim.two_link)."""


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
    """"1dof" or "two-link" (the HUALEX leg walking with the gait pilot, sim.two_link)."""


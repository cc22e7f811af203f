"""The one hardware boundary: ``Plant`` (read / write), its faults, and a lazy registry.

A plant is a simulator or a rig; the engine never knows which.  The registry
maps names to ``"module:Class"`` strings imported only when chosen, so
``backend`` imports no simulator code and a missing driver breaks only itself.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable, Protocol, runtime_checkable

from .types import Command, PlantState

__all__ = ["Plant", "PlantFault", "register_plant", "create_plant", "plant_names"]


class PlantFault(RuntimeError):
    """The plant cannot be trusted any more (stale, corrupt, bus error).

    The engine answers it with zero torque and a latched fault ``name`` (a key of
    ``backend.safety.FAULT_CODES``, e.g. ``"can_watchdog"``) carrying ``reason``.
    """

    def __init__(self, reason: str, name: str = "plant_fault") -> None:
        self.reason = reason
        self.name = name
        super().__init__(reason)


@runtime_checkable
class Plant(Protocol):
    """A controllable leg.  Threading: all four calls come from the control thread."""

    dt: float
    """Control period the plant was built for (s)."""

    def start(self) -> None:
        """Connect / reset.  May raise PlantFault."""

    def read(self, t: float, dt: float) -> PlantState:
        """The newest state at engine time ``t``; a simulator first integrates over ``dt``.

        May raise PlantFault.
        """

    def write(self, cmd: Command) -> None:
        """Apply ``cmd`` (held until the next write)."""

    def stop(self) -> None:
        """Command zero torque and release resources; idempotent."""


_REGISTRY: dict[str, str] = {
    "sim": "sim.plant:SimPlant",
    "can": "backend.can_rig:CanPlant",
}


def register_plant(name: str, target: str) -> None:
    """Register ``"module:Class"`` under ``name``."""
    _REGISTRY[name] = target


def plant_names() -> list[str]:
    return sorted(_REGISTRY)


def create_plant(name: str, **kwargs: Any) -> Plant:
    """Import and construct the plant registered as ``name``."""
    try:
        target = _REGISTRY[name]
    except KeyError:
        raise ValueError(f"plant = {name!r} is not allowed: must be one of {', '.join(plant_names())}") from None
    module, _, cls = target.partition(":")
    factory: Callable[..., Plant] = getattr(importlib.import_module(module), cls)
    return factory(**kwargs)

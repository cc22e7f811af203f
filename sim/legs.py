"""The leg registry: a leg is data.

One :class:`LegSpec` per leg -- its joint names, its dynamics (eq. 8 as the N = 1
case of eq. 9, or chains of the two-link eq. 9), its parameter set, its URDF,
the pilots it accepts and its study's defaults.  Everything downstream is built
from the description: the simulated plant (:class:`sim.plant.SimPlant`), the
engine (:func:`sim.scenarios.build_engine`), the trial log and its columns
(:class:`sim.log.TrialLog`), the metrics (:func:`sim.metrics.metrics`), the
telemetry record (``backend.telemetry.sample_dtype``), the recording, the
WebSocket messages and the 3D scene.

* ``1dof`` -- the rotary link of Table 1 (one joint, floats).
* ``two-link`` -- the HUALEX swing leg: hip and knee (Sec. 3.1.2).
* ``bilateral`` -- both legs' hip and knee, the right leg half a gait cycle
  behind the left: four joints on one shared gait phase.  Nothing in the code
  is written for it but this entry.
"""

from __future__ import annotations

from dataclasses import dataclass

from backend.params import ParameterError

from . import dynamics as _dyn

__all__ = ["LegSpec", "LEGS", "LEG_NAMES", "leg_spec", "ALL_JOINTS"]


@dataclass(frozen=True)
class LegSpec:
    """One leg, described."""

    name: str
    """Registry name (``mipexo simulate --leg``, ``serve --leg``, the API's ``leg``)."""
    dynamics: object
    """The :mod:`sim.dynamics` object: joint count, joint names, RK4."""
    params: str
    """Parameter dataclass of the plant: ``"LegParams"`` (sim.leg) or ``"TwoLinkParams"`` (backend.control.two_link_model)."""
    urdf: str
    """File name of its URDF in the packaged assets (``urdf/``)."""
    pilots: tuple[str, ...]
    """Pilots it accepts (the first is the default)."""
    model_error: float
    """Default model error of its study (Table 1 conditions set their own)."""
    chains: int = 0
    """0: the scalar 1-DOF composition (eq. 7 on floats); k >= 1: k two-link chains (eq. 11, N = 2k joints)."""
    doc: str = ""

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(self.dynamics.joints)

    @property
    def n_joints(self) -> int:
        return self.dynamics.n

    def default_params(self):
        """The plant's parameters (the paper's bar, or the HUALEX uniform rods)."""
        if self.params == "LegParams":
            from .leg import LegParams

            return LegParams()
        from backend.control.two_link_model import TwoLinkParams

        return TwoLinkParams()

    def make_pilot(self, name: str | None = None, *, speed: float = 1.0):
        """The pilot ``name`` (default: the leg's first) for this leg; ParameterError names the allowed ones."""
        name = name or self.pilots[0]
        if name not in self.pilots:
            raise ParameterError("pilot", name, f"one of {', '.join(map(repr, self.pilots))} for the {self.name} leg")
        if name == "gait":
            from .gait import GaitParams, GaitPilot

            if self.chains > 1:
                from .bilateral import BilateralGaitPilot

                return BilateralGaitPilot(GaitParams(speed=speed))
            return GaitPilot(GaitParams(speed=speed))
        from .pilots import make_pilot

        return make_pilot(name)

    def describe(self) -> dict:
        return {"name": self.name, "joints": list(self.joints), "urdf": self.urdf, "pilots": list(self.pilots), "model_error": self.model_error, "doc": self.doc}


LEGS: dict[str, LegSpec] = {
    spec.name: spec
    for spec in (
        LegSpec("1dof", _dyn.ONE_DOF, "LegParams", "leg_1dof.urdf", ("sine", "multi"), 0.0, 0, "the rotary link of Table 1 (eq. 8)"),
        LegSpec("two-link", _dyn.TWO_LINK, "TwoLinkParams", "leg_two_link.urdf", ("gait",), 0.2, 1, "the HUALEX swing leg: hip and knee (eq. 9-10 corrected)"),
        LegSpec("bilateral", _dyn.BILATERAL, "TwoLinkParams", "legs_bilateral.urdf", ("gait",), 0.2, 2, "both legs' hip and knee, half a gait cycle apart"),
    )
}
"""Every leg, by name."""

LEG_NAMES: tuple[str, ...] = tuple(LEGS)

ALL_JOINTS: tuple[str, ...] = tuple(dict.fromkeys(j for spec in LEGS.values() if spec.n_joints > 1 for j in spec.joints))
"""Joint names of every multi-joint leg, once each, in registry order (the live telemetry record's per-joint columns)."""


def leg_spec(name: str) -> LegSpec:
    """The leg ``name``; ParameterError names the registered ones."""
    try:
        return LEGS[name]
    except KeyError:
        raise ParameterError("leg", name, "one of " + ", ".join(map(repr, LEG_NAMES))) from None

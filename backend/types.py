"""The records that cross the engine's boundaries, in SI units.

Joint quantities are ``float`` for the 1-DOF leg and ``numpy.ndarray`` of
shape ``(n_joints,)`` for multi-joint legs; the field names are the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np

Joint = Union[float, np.ndarray]

NAN = float("nan")

# Status bits a plant may raise in PlantState.status (a rig reports them in JointState).
STATUS_OK = 0
STATUS_SENSOR_FAULT = 1 << 0
STATUS_STALE = 1 << 1
STATUS_BUS_ERROR = 1 << 2
STATUS_ESTOP = 1 << 3


@dataclass(slots=True)
class PlantState:
    """What a plant reports at the start of a tick."""

    t: float
    """Plant time of this state (s)."""
    theta: Joint
    """Exoskeleton joint angle (rad), as the encoder reports it."""
    dtheta: Joint
    """Exoskeleton joint velocity (rad/s)."""
    theta_h: Joint = NAN
    """Pilot joint angle from the inclinometers (rad); NaN when the rig has none."""
    dtheta_h: Joint = NAN
    """Pilot joint velocity (rad/s); NaN when the rig has none."""
    tau_h: Joint = NAN
    """Measured interaction torque eq. 13 (N·m); NaN when the rig has no sensor."""
    gait_event: int = 0
    """1 on the tick a heel strike (start of a gait cycle) was detected, else 0."""
    stance: bool = False
    """True while the foot is on the ground (plantar sensor); the foot whose heel strikes are the gait events."""
    status: int = STATUS_OK
    """Bit field of STATUS_* flags raised by the plant."""
    contact: tuple | None = None
    """Legs with several feet: each joint's own foot on the ground (a tuple of bools, joint order); None: ``stance`` for every joint."""


@dataclass(slots=True)
class Prediction:
    """The interaction predictor's output for one tick (eqs. 1-4)."""

    phi: float
    """Oscillator phase in [0, 2pi), growing with time; 0 at the pilot's heel strike."""
    omega: float
    """Oscillator angular frequency 1/tau (rad/s)."""
    theta_hat: Joint
    """Predicted pilot angle theta_hat_h (rad), eq. 2."""
    dtheta_hat: Joint
    """Predicted pilot velocity (rad/s), eq. 2."""
    authority: Joint = 1.0
    """Gate on the predictor's torque in [0, 1] (1 = full eq. 6 torque); per joint for multi-joint legs."""


@dataclass(slots=True)
class Command:
    """Torque to apply, with its terms for logging."""

    tau: Joint
    """Total commanded torque (N·m)."""
    tau_hat_h: Joint = 0.0
    """Predictor term, eq. 6 (N·m), already multiplied by the authority."""
    tau_c: Joint = 0.0
    """Model-based term, eq. 7 / eq. 11 (N·m)."""
    enable: bool = True
    """Actuator enable; False commands zero torque with the drive disabled."""


ZERO_COMMAND = Command(tau=0.0, tau_hat_h=0.0, tau_c=0.0, enable=False)

# One telemetry record per tick: the columns of `mipexo simulate --csv` and of the ring.
SAMPLE_FIELDS: tuple[str, ...] = (
    "t",
    "theta_h",
    "dtheta_h",
    "theta",
    "dtheta",
    "theta_hat",
    "dtheta_hat",
    "tau_h",
    "tau_hat_h",
    "tau_c",
    "tau_cmd",
    "phi",
    "authority",
    "gait_event",
    "fault",
)

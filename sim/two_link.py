"""The HUALEX swing leg in simulation: two-link dynamics (eq. 9-10 corrected), its SimPlant and trials.

The dynamics functions live in :mod:`backend.control.two_link_model` (the
controller's model needs them too) and are re-exported here.  The plant
mirrors the 1-DOF :class:`sim.plant.SimPlant`: RK4, the last torque held over
the control period, the pilot coupled joint by joint through eq. 13,

    tau_h = k_c (x_h - x) + k_b (x_h' - x'),

and the same sensor model (:class:`sim.plant.SensorParams`).  Gait events and
stance come from the pilot's simulated foot contact (:class:`sim.gait.GaitPilot`).
The leg is the top-fixed two-link swing model through the whole cycle: the
ground reaction of stance (the paper's three-link stance model, Fig. 5) is not
simulated.
"""

from __future__ import annotations



from backend.control.two_link_model import (
    JOINTS,
    TwoLinkParams,
    coriolis,
    coriolis_matrix,
    energy,
    forward_dynamics,
    friction,
    gravity,
    joint_terms,
    mass_matrix,
    to_joint,
    to_paper,
)

from .gait import GaitParams, GaitPilot
from .plant import SensorParams, SimPlant, TrueState

__all__ = [
    "TwoLinkParams",
    "mass_matrix",
    "coriolis",
    "coriolis_matrix",
    "gravity",
    "friction",
    "energy",
    "forward_dynamics",
    "joint_terms",
    "to_joint",
    "to_paper",
    "rk4_step",
    "TwoLinkPlant",
    "TwoLinkTruth",
    "JOINTS",
    "HUALEX_SPEEDS",
    "TwoLinkLog",
    "build_two_link_engine",
    "run_two_link",
    "two_link_metrics",
    "two_link_predictor_params",
    "two_link_dmp_params",
    "two_link_urdf",
    "leg_1dof_urdf",
    "URDF_DIR",
]


from ._two_link_rk4 import _accel, rk4_step  # noqa: E402,F401  (re-exported)


TwoLinkTruth = TrueState
"""The two-link ground truth is the one plant's :class:`sim.plant.TrueState` (arrays of shape (2,), and ``stance``)."""


def TwoLinkPlant(pilot: GaitPilot | None = None, leg: TwoLinkParams | None = None, sensors: SensorParams | None = None, *, dt: float = 1e-3, substeps: int = 1) -> SimPlant:
    """The simulated two-link leg with its walking pilot: the one :class:`sim.plant.SimPlant` on the two-link dynamics.

    States and torques at the interface are in joint coordinates (hip, knee
    flexion), arrays of shape (2,).  A gait event is raised on the tick the
    pilot's foot touches down (swing -> stance of the simulated foot contact)
    and on the first tick.

    Args:
        pilot: a :class:`sim.gait.GaitPilot` (default: 1.0 m/s).
        leg: physical parameters (default: ``TwoLinkParams()``, uniform rods).
        sensors: sensor model (default: ideal).
        dt: control period (s).
        substeps: RK4 steps per control period.
    """
    from .dynamics import TWO_LINK

    return SimPlant(pilot if pilot is not None else GaitPilot(GaitParams()), leg if leg is not None else TwoLinkParams(), sensors, dt=dt, substeps=substeps, dynamics=TWO_LINK)


from ._two_link_trials import (  # noqa: E402  (re-exported: the trials are built from the plant above)
    HUALEX_SPEEDS,
    LOG_FIELDS,  # noqa: F401
    TWO_LINK_KERNELS,  # noqa: F401
    TwoLinkLog,
    build_two_link_engine,
    run_two_link,
    two_link_dmp_params,
    two_link_metrics,
    two_link_predictor_params,
)
from .urdf import URDF_DIR, leg_1dof_urdf, two_link_urdf  # noqa: E402  (re-exported)

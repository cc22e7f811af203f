"""Leg dynamics behind the one simulated plant: eq. 8 (N = 1), eq. 9 (the two-link chain), and chains of them.

    M(q) q'' + C(q, q') + G(q) + B q' = tau + tau_h                         (eq. 9; eq. 8 is N = 1)
    tau_h = k_c (x_h - x) + k_b (x_h' - x')                                  (eq. 13, joint by joint)

A *dynamics* object is stateless: the plant (:class:`sim.plant.SimPlant`) owns
the state and the parameters and asks the dynamics to step them.  Each kind
keeps its own unrolled scalar RK4 (one call per control period, no numpy: a
numpy call on a 2-vector costs about a microsecond), so N joints need no new
plant, only a description of their dynamics:

* :data:`ONE_DOF` -- eq. 8, the leg of Table 1 (:mod:`sim.leg`); angles are floats.
* :data:`TWO_LINK` -- eq. 9-10 corrected, the HUALEX swing leg (:mod:`sim.two_link`);
  integrated in the paper's coordinates, reported in joint coordinates (hip, knee flexion).
* :class:`Chains` -- independent chains side by side (block-diagonal M): RK4 of a
  block-diagonal system is RK4 of each block, exactly.  :data:`BILATERAL` is two
  two-link chains, the left and the right leg.

Interface of a dynamics object (``p`` is the plant's parameter dataclass):

* ``n``, the number of joints; ``initial(pilot)`` -> (q, dq) strapped to the pilot at t = 0;
* ``step(p, t, q, dq, u, h, pilot, end)`` -> (q, dq) after one RK4 step of ``h`` with ``u`` held;
* ``joint(q, dq)`` -> (x, v) in joint coordinates (floats for N = 1, tuples otherwise);
* ``pilot_at(pilot, t, end)`` -> (x_h, v_h) of the pilot at ``t`` (``end``: the last stage's sample, if kept);
* ``model_tau(tau)`` -> the held input in the dynamics' coordinates; ``energy(p, q, dq)``.
"""

from __future__ import annotations

from backend.control.two_link_model import HIP_OFFSET, energy as _two_link_energy

from . import leg as _leg
from . import _two_link_rk4 as _tl

__all__ = ["OneDof", "TwoLink", "Chains", "ONE_DOF", "TWO_LINK", "BILATERAL"]


class OneDof:
    """Eq. 8: J th'' + B th' + m g l sin(th) = tau + tau_h (floats throughout)."""

    n = 1
    joints = ("joint",)
    coordinates = "joint angle theta (rad), 0 = hanging straight down"

    @staticmethod
    def default_pilot():
        from .pilots import SinePilot

        return SinePilot()

    @staticmethod
    def initial(pilot):
        return pilot(0.0)

    @staticmethod
    def step(p, t, q, dq, u, h, pilot, end):
        return _leg.rk4_step(p, t, q, dq, u, h, pilot, end)

    @staticmethod
    def joint(q, dq):
        return q, dq

    @staticmethod
    def pilot_at(pilot, t, end):
        # the RK4 stage at the end of the last step sampled the pilot already
        return (end[0], end[1]) if end is not None else pilot(t)

    @staticmethod
    def model_tau(tau):
        return tau

    @staticmethod
    def energy(p, q, dq) -> float:
        return _leg.energy(p, q, dq)


class TwoLink:
    """Eq. 9-10 corrected: the top-fixed thigh + shank chain, in the paper's coordinates inside."""

    n = 2
    joints = ("hip", "knee")
    coordinates = "joint: hip flexion = theta1 + pi/2, knee flexion = -theta2 (rad)"

    @staticmethod
    def default_pilot():
        from .gait import GaitParams, GaitPilot

        return GaitPilot(GaitParams())

    @staticmethod
    def initial(pilot):
        h, k, dh, dk = pilot.sample(0.0)
        return (h - HIP_OFFSET, -k), (dh, -dk)

    @staticmethod
    def step(p, t, q, dq, u, h, pilot, end):
        return _tl.rk4_step(p, t, q, dq, u, h, pilot)

    @staticmethod
    def joint(q, dq):
        return (q[0] + HIP_OFFSET, -q[1]), (dq[0], -dq[1])

    @staticmethod
    def pilot_at(pilot, t, end):
        h, k, dh, dk = pilot.sample(t)
        return (h, k), (dh, dk)

    @staticmethod
    def model_tau(tau):
        return (tau[0], -tau[1])  # joint -> paper coordinates

    @staticmethod
    def energy(p, q, dq) -> float:
        return _two_link_energy(q, dq, p)


class Chains:
    """Independent chains of one kind side by side (block-diagonal M, C, G, B): joints chain by chain.

    The pilot of a chains plant has ``chains`` (one pilot per chain, e.g.
    :class:`sim.gait.BilateralGaitPilot`) and ``sample(t)`` giving every joint.
    """

    def __init__(self, link, count: int) -> None:
        self.link = link
        self.count = count
        self.n = link.n * count
        sides = ("left", "right") if count == 2 else tuple(f"leg{i}" for i in range(count))
        self.joints = tuple(f"{s}_{j}" for s in sides for j in link.joints)
        self.coordinates = f"{count} chains, each {link.coordinates}"

    def default_pilot(self):
        from .bilateral import BilateralGaitPilot
        from .gait import GaitParams

        return BilateralGaitPilot(GaitParams())

    def initial(self, pilot):
        qs, dqs = zip(*(self.link.initial(c) for c in pilot.chains))
        return qs, dqs

    def step(self, p, t, q, dq, u, h, pilot, end):
        step = self.link.step
        qs, dqs = [], []
        for qi, dqi, ui, ci in zip(q, dq, u, pilot.chains):
            qn, dqn = step(p, t, qi, dqi, ui, h, ci, None)
            qs.append(qn)
            dqs.append(dqn)
        return tuple(qs), tuple(dqs)

    def joint(self, q, dq):
        x: list = []
        v: list = []
        joint = self.link.joint
        for qi, dqi in zip(q, dq):
            xi, vi = joint(qi, dqi)
            x += xi
            v += vi
        return tuple(x), tuple(v)

    def pilot_at(self, pilot, t, end):
        s = pilot.sample(t)
        n = self.n
        return tuple(s[:n]), tuple(s[n:])

    def model_tau(self, tau):
        k = self.link.n
        return tuple(self.link.model_tau(tau[i * k : (i + 1) * k]) for i in range(self.count))

    def energy(self, p, q, dq) -> float:
        return sum(self.link.energy(p, qi, dqi) for qi, dqi in zip(q, dq))


ONE_DOF = OneDof()
TWO_LINK = TwoLink()
BILATERAL = Chains(TWO_LINK, 2)

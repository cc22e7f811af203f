"""SAC (eq. 11) and MIP (eqs. 11-12) for the two-link HUALEX swing leg, and its two-joint predictor.

    T_c   = G(x) + (1 - 1/alpha) (M_hat(x) x'' + C_hat(x, x') + B_hat x')            (eq. 11)
    T_h^  = k_s (x_hat_h - x) + k_d (x_hat_h' - x')                                   (eq. 12)
    T     = T_h^ + T_c        (MIP);        T = T_c        (SAC)

in joint coordinates x = (hip, knee flexion) (``two_link_model``).  Eq. 11 as
printed has no friction term; ``B_hat x'`` is eq. 7's, carried over so that
SAC reduces to eq. 7 joint by joint.  G carries no hat in eq. 11: it comes
from the design model, M_hat / C_hat / B_hat from the identified one
(``model_error`` scales them).

The predictor is the 1-DOF :class:`~backend.control.predictor.DmpPredictor`,
once per joint, composed so that both DMPs run on **one** oscillator phase: the
knee predictor's oscillator is a read-only view of the hip predictor's (it
never advances on its own), so the phase, the gait period and the resets at
heel strike are shared exactly.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..gains import Gains
from ..params import ParameterError
from ..types import Command, PlantState, Prediction
from .dmp import DmpParams
from .predictor import DmpPredictor, PredictorParams
from .mip import BlendedController, ModeBlend
from .sac import AccelEstimator, AccelParams
from .two_link_model import TwoLinkParams, joint_terms

__all__ = ["TwoLinkController", "TwoJointPredictor", "sac_torque"]

def sac_torque(x, dx, ddx, model: TwoLinkParams, alpha: float, gravity_model: TwoLinkParams | None = None) -> np.ndarray:
    """Eq. 11 in joint coordinates for a given acceleration (N·m), shape (2,)."""
    M, C, _ = joint_terms(x, dx, model)
    G = joint_terms(x, dx, gravity_model if gravity_model is not None else model)[2]
    B = np.array([model.B1, model.B2])
    c = 1.0 - 1.0 / alpha
    return G + c * (M @ np.asarray(ddx, dtype=float) + C + B * np.asarray(dx, dtype=float))


class TwoLinkController(BlendedController):
    """MIP / SAC for the two-link leg (one class; the mode can switch during a trial).

    Args:
        model: the controller's identified model (M_hat, C_hat, B_hat).
        mode: "mip" or "sac".
        accel: where eq. 11's x'' comes from: ``measured`` (finite difference,
            what a rig has) or ``implicit`` (the algebraic loop solved with the
            plant's true model; simulation only).
        gravity_model: the design model that gives G (default: ``model``).
        plant: the simulated plant's true parameters (``implicit`` only).
        dt: control period (s).
        switch_time: a mode switch blends the predictor torque over this time (s).
    """

    def __init__(
        self,
        model: TwoLinkParams,
        *,
        mode: str = "mip",
        accel: AccelParams | None = None,
        gravity_model: TwoLinkParams | None = None,
        plant: TwoLinkParams | None = None,
        dt: float = 1e-3,
        switch_time: float = 0.2,
    ) -> None:
        self.model = model
        self.gravity_model = gravity_model if gravity_model is not None else model
        self.accel_params = accel if accel is not None else AccelParams()
        if self.accel_params.source == "implicit" and plant is None:
            raise ParameterError("accel.source", "implicit", "'measured' unless the plant's true parameters are given (simulation only)")
        self.plant = plant
        self.dt = float(dt)
        self.switch_time = float(switch_time)
        self.accel = AccelEstimator(self.accel_params, self.dt)
        self._B_hat = np.array([model.B1, model.B2])
        self._B = None if plant is None else np.array([plant.B1, plant.B2])
        self.blend = ModeBlend(mode, self.dt, self.switch_time)

    def step(self, state: PlantState, pred: Prediction, gains: Gains) -> Command:
        x = np.asarray(state.theta, dtype=float)
        dx = np.asarray(state.dtheta, dtype=float)
        w = self.blend.advance()
        if w == 0.0:
            tau_hat = np.zeros(2)
        else:
            a = w * np.asarray(pred.authority, dtype=float)
            tau_hat = a * (gains.k_s * (np.asarray(pred.theta_hat) - x) + gains.k_d * (np.asarray(pred.dtheta_hat) - dx))
        M_hat, C_hat, _ = joint_terms(x, dx, self.model)
        G_d = joint_terms(x, dx, self.gravity_model)[2]
        c = 1.0 - 1.0 / gains.alpha
        fr_hat = self._B_hat * dx
        if self.accel_params.source == "implicit":
            # eq. 9 at this instant with eq. 11 substituted, solved for x'':
            # (M - c M_hat) x'' = T_h^ + T_h + G_d - G - C + c C_hat - B x' + c B_hat x'
            M, C, G = joint_terms(x, dx, self.plant)
            tau_h = np.asarray(state.tau_h, dtype=float)
            if not np.all(np.isfinite(tau_h)):
                tau_h = np.zeros(2)
            rhs = tau_hat + tau_h + G_d - G - C + c * C_hat - self._B * dx + c * fr_hat
            ddx = np.linalg.solve(M - c * M_hat, rhs)
            self.accel.update(dx)
        else:
            ddx = np.array(self.accel.update(dx), dtype=float, copy=True) * np.ones(2)
        tau_c = G_d + c * (M_hat @ ddx + C_hat + fr_hat)
        return Command(tau=tau_hat + tau_c, tau_hat_h=tau_hat, tau_c=tau_c, enable=True)


class _SharedPhase:
    """A read-only view of another predictor's oscillator: same phase, never advanced twice."""

    def __init__(self, leader: DmpPredictor) -> None:
        self._leader = leader

    @property
    def _osc(self):
        return self._leader.osc

    z = property(lambda self: self._osc.z)
    ku = property(lambda self: self._osc.ku)
    tau = property(lambda self: self._osc.tau)
    omega = property(lambda self: self._osc.omega)
    period = property(lambda self: self._osc.period)
    phi = property(lambda self: self._osc.phi)
    energy = property(lambda self: self._osc.energy)
    p = property(lambda self: self._osc.p)

    def step(self, dt: float) -> float:  # the leader has advanced this tick already
        return self._osc.phi

    def set_period(self, period: float) -> None:  # the leader's own gait event does it
        pass

    def reset_phase(self, phi: float = 0.0) -> None:
        pass


class TwoJointPredictor:
    """One rhythmic DMP (the lead's DmpPredictor) per joint on a shared oscillator phase.

    Args:
        params: PredictorParams for both joints, or one per joint (hip, knee).
        dmp: DMP structure for both joints (default: the lead's DmpParams for the mode).
        dt: control period (s).
        pretrain: optional ``(pattern, period)``: pattern of shape (2, M) (rad,
            uniform phase grid from heel strike) that each DMP is fitted to before
            the trial ("trained initially through normal walking trajectories",
            Sec. 3.2.2); the oscillator starts with ``period``.
    """

    def __init__(
        self,
        params: PredictorParams | Sequence[PredictorParams] | None = None,
        *,
        dmp: DmpParams | None = None,
        dt: float = 1e-3,
        pretrain: tuple[np.ndarray, float] | None = None,
    ) -> None:
        if params is None or isinstance(params, PredictorParams):
            params = (params or PredictorParams(),) * 2
        params = tuple(params)
        if len(params) != 2:
            raise ParameterError("TwoJointPredictor.params", params, "one PredictorParams or one per joint (hip, knee)")
        self.pretrain = None
        if pretrain is not None:
            pattern, period = pretrain
            pattern = np.asarray(pattern, dtype=float)
            if pattern.ndim != 2 or pattern.shape[0] != 2 or pattern.shape[1] < 8:
                raise ParameterError("pretrain.pattern", pattern.shape, "an array of shape (2, M), M >= 8")
            self.pretrain = (pattern, float(period))
            params = tuple(p.replace(nominal_period=float(period)) for p in params)
        self.params = params
        self.dt = dt
        self.joints = tuple(DmpPredictor(p, dmp, dt=dt) for p in params)
        self.reset()

    def reset(self) -> None:
        hip, knee = self.joints
        for j in self.joints:
            j.reset()
        knee.osc = _SharedPhase(hip)
        if self.pretrain is not None:
            pattern, period = self.pretrain
            for j, pat in zip(self.joints, pattern):
                j.pretrain(pat, period)
            knee.osc = _SharedPhase(hip)

    @property
    def gate_events(self) -> int:
        return sum(j.gate_events for j in self.joints)

    @property
    def cycles_learned(self) -> int:
        return self.joints[0].cycles_learned

    def step(self, state: PlantState, dt: float, gains: Gains) -> Prediction:
        th = np.asarray(state.theta, dtype=float)
        out = []
        for i, j in enumerate(self.joints):  # the hip (leader) first: it advances the shared phase
            sub = PlantState(
                t=state.t,
                theta=float(th[i]),
                dtheta=float(state.dtheta[i]),
                theta_h=_item(state.theta_h, i),
                dtheta_h=_item(state.dtheta_h, i),
                tau_h=_item(state.tau_h, i),
                gait_event=state.gait_event,
                stance=state.stance,
                status=state.status,
            )
            out.append(j.step(sub, dt, gains))
        hip, knee = out
        return Prediction(
            phi=hip.phi,
            omega=hip.omega,
            theta_hat=np.array([hip.theta_hat, knee.theta_hat]),
            dtheta_hat=np.array([hip.dtheta_hat, knee.dtheta_hat]),
            authority=np.array([hip.authority, knee.authority]),
        )


def _item(v, i: int) -> float:
    if isinstance(v, float):
        return v
    return float(v[i])




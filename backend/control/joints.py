"""SAC (eq. 11) and MIP (eqs. 11-12) for a leg of N joints, and its N-joint predictor on one shared phase.

    T_c   = G(x) + (1 - 1/alpha) (M_hat(x) x'' + C_hat(x, x') + B_hat x')            (eq. 11)
    T_h^  = k_s (x_hat_h - x) + k_d (x_hat_h' - x')                                   (eq. 12)
    T     = T_h^ + T_c        (MIP);        T = T_c        (SAC)

in joint coordinates.  Eq. 11 as printed has no friction term; ``B_hat x'`` is
eq. 7's, carried over so that SAC reduces to eq. 7 joint by joint.  G carries no
hat in eq. 11: it comes from the design model, M_hat / C_hat / B_hat from the
identified one (``model_error`` scales them).  The model is a
:class:`~backend.control.two_link_model.TwoLinkParams` (the HUALEX swing leg) or
a :class:`ChainModel` (chains side by side, e.g. both legs: block-diagonal M).

The predictor is the 1-DOF :class:`~backend.control.predictor.DmpPredictor`,
once per joint, composed so that every DMP runs on **one** phase: the
followers' oscillators are read-only views of the leader's (they never
advance on their own), so the phase, the gait period and the resets at heel
strike are shared exactly.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..gains import Gains
from ..params import ParameterError
from ..types import Command, PlantState, Prediction
from .dmp import DmpParams
from .mip import BlendedController, ModeBlend
from .predictor import DmpPredictor, PredictorParams
from .sac import AccelEstimator, AccelParams
from .two_link_model import HIP_OFFSET, TwoLinkParams, _consts, joint_terms

__all__ = ["JointController", "JointPredictor", "SharedPhase", "ChainModel", "sac_torque", "terms"]


class ChainModel:
    """``count`` identical chains side by side (both legs): block-diagonal M, C, G and B in joint order.

    Args:
        link: each chain's parameters (the two-link leg).
        count: number of chains.
    """

    def __init__(self, link: TwoLinkParams, count: int = 2) -> None:
        self.link = link
        self.count = int(count)
        self.n = 2 * self.count

    def terms(self, x, dx):
        n = self.n
        M = np.zeros((n, n))
        C = np.empty(n)
        G = np.empty(n)
        for k in range(self.count):
            s = slice(2 * k, 2 * k + 2)
            M[s, s], C[s], G[s] = joint_terms(x[s], dx[s], self.link)
        return M, C, G

    def scaled(self, factor: float) -> "ChainModel":
        return ChainModel(self.link.scaled(factor), self.count)

    def to_dict(self) -> dict:
        return {"chains": self.count, "link": self.link.to_dict()}


def _n_joints(model) -> int:
    return model.n if isinstance(model, ChainModel) else 2


def _links(model) -> tuple:
    """Each chain's parameters, in joint order."""
    return (model.link,) * model.count if isinstance(model, ChainModel) else (model,)


def _floats(v, n: int) -> list:
    """Per-joint Python floats of a joint quantity (an array, a sequence, or one value for every joint)."""
    if type(v) is np.ndarray:
        return v.tolist()
    if isinstance(v, (int, float)):
        return [float(v)] * n
    return v.tolist() if isinstance(v, np.ndarray) else [float(a) for a in v]


def _friction(model) -> np.ndarray:
    if isinstance(model, ChainModel):
        return np.array([model.link.B1, model.link.B2] * model.count)
    return np.array([model.B1, model.B2])


def terms(x, dx, model):
    """(M, C, G) of ``model`` in joint coordinates."""
    if isinstance(model, ChainModel):
        return model.terms(np.asarray(x, dtype=float), np.asarray(dx, dtype=float))
    return joint_terms(x, dx, model)


def sac_torque(x, dx, ddx, model: TwoLinkParams, alpha: float, gravity_model: TwoLinkParams | None = None) -> np.ndarray:
    """Eq. 11 in joint coordinates for a given acceleration (N·m), shape (N,)."""
    M, C, _ = terms(x, dx, model)
    G = terms(x, dx, gravity_model if gravity_model is not None else model)[2]
    B = _friction(model)
    c = 1.0 - 1.0 / alpha
    return G + c * (M @ np.asarray(ddx, dtype=float) + C + B * np.asarray(dx, dtype=float))


class JointController(BlendedController):
    """MIP / SAC for a leg of N joints (one class; the mode can switch during a trial).

    Args:
        model: the controller's identified model (M_hat, C_hat, B_hat): a
            :class:`TwoLinkParams` (one chain) or a :class:`ChainModel`.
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
        self.n = _n_joints(model)
        self._B_hat = _friction(model)
        self._B = None if plant is None else _friction(plant)
        self.blend = ModeBlend(mode, self.dt, self.switch_time)
        self._links = tuple(zip(_links(model), _links(self.gravity_model)))
        # per chain, the configuration-independent products of _terms: M_hat, C_hat, B_hat of the model, G of the design
        self._chain_consts = tuple(_consts(m)[:3] + (m.B1, m.B2) + _consts(g)[3:] for m, g in self._links)
        self._v_prev = None
        self._acc = [0.0] * self.n

    def step(self, state: PlantState, pred: Prediction, gains: Gains) -> Command:
        if self.accel_params.source == "implicit":
            return self._step_implicit(state, pred, gains)
        # scalar math, chain by chain: numpy on 2-vectors costs ~1 us a call (docs/ARCHITECTURE.md)
        n = self.n
        xs = _floats(state.theta, n)
        dxs = _floats(state.dtheta, n)
        w = self.blend.advance()
        if w == 0.0:
            th = [0.0] * n
        else:
            auth = _floats(pred.authority, n)
            hat, dhat = _floats(pred.theta_hat, n), _floats(pred.dtheta_hat, n)
            ks, kd = gains.k_s, gains.k_d
            th = [(w * a) * (ks * (h - x) + kd * (dh - dx)) for a, h, x, dh, dx in zip(auth, hat, xs, dhat, dxs)]
        # eq. 7's one-step-old finite difference (AccelEstimator's arithmetic), joint by joint
        v_prev, acc, alpha, dt = self._v_prev, self._acc, self.accel._alpha, self.dt
        if v_prev is not None:
            acc = [a + alpha * ((v - p) / dt - a) for a, v, p in zip(acc, dxs, v_prev)]
            self._acc = acc
        self._v_prev = dxs
        c = 1.0 - 1.0 / gains.alpha
        tc = [0.0] * n
        cos, sin = math.cos, math.sin
        for i, (m2l1c2, a22, k11, B1, B2, g1, g2) in zip(range(0, n, 2), self._chain_consts):
            # two_link_model._terms(link) and its G with the design's products, inlined in its order (same bits)
            x0, x1, d0, d1 = xs[i], xs[i + 1], dxs[i], dxs[i + 1]
            t1, t2, e2 = x0 - HIP_OFFSET, -x1, -d1
            cq = cos(t2)
            M11 = k11 + 2.0 * m2l1c2 * cq
            M12 = a22 + m2l1c2 * cq
            hs = m2l1c2 * sin(t2)
            C1 = -hs * (2.0 * d0 * e2 + e2 * e2)
            C2 = hs * d0 * d0
            g12 = g2 * cos(t1 + t2)
            G1 = g1 * cos(t1) + g12
            a0, a1 = acc[i], acc[i + 1]
            tc[i] = G1 + c * ((M11 * a0 + (-M12) * a1) + C1 + B1 * d0)
            tc[i + 1] = -g12 + c * (((-M12) * a0 + a22 * a1) + (-C2) + B2 * d1)
        tau_hat = np.array(th)
        tau_c = np.array(tc)
        return Command(tau=np.array([a + b for a, b in zip(th, tc)]), tau_hat_h=tau_hat, tau_c=tau_c, enable=True)

    def reset(self) -> None:
        super().reset()
        self._v_prev = None
        self._acc = [0.0] * self.n

    def _step_implicit(self, state: PlantState, pred: Prediction, gains: Gains) -> Command:
        """Eq. 9 at this instant with eq. 11 substituted, solved for x'' (simulation only; numpy)."""
        x = np.asarray(state.theta, dtype=float)
        dx = np.asarray(state.dtheta, dtype=float)
        w = self.blend.advance()
        if w == 0.0:
            tau_hat = np.zeros(self.n)
        else:
            a = w * np.asarray(pred.authority, dtype=float)
            tau_hat = a * (gains.k_s * (np.asarray(pred.theta_hat) - x) + gains.k_d * (np.asarray(pred.dtheta_hat) - dx))
        M_hat, C_hat, _ = terms(x, dx, self.model)
        G_d = terms(x, dx, self.gravity_model)[2]
        c = 1.0 - 1.0 / gains.alpha
        fr_hat = self._B_hat * dx
        # (M - c M_hat) x'' = T_h^ + T_h + G_d - G - C + c C_hat - B x' + c B_hat x'
        M, C, G = terms(x, dx, self.plant)
        tau_h = np.asarray(state.tau_h, dtype=float)
        if not np.all(np.isfinite(tau_h)):
            tau_h = np.zeros(self.n)
        rhs = tau_hat + tau_h + G_d - G - C + c * C_hat - self._B * dx + c * fr_hat
        ddx = np.linalg.solve(M - c * M_hat, rhs)
        self.accel.update(dx)
        tau_c = G_d + c * (M_hat @ ddx + C_hat + fr_hat)
        return Command(tau=tau_hat + tau_c, tau_hat_h=tau_hat, tau_c=tau_c, enable=True)


class SharedPhase:
    """A read-only view of the leader's phase object (its oscillator): same phase, never advanced twice.

    Every read goes to the leader's ``osc`` *now*, so the leader may swap its
    phase object (another phase estimator) at any time and every follower
    follows.  Advancing, re-timing and resetting are the leader's.  The fields a
    predictor reads every tick are properties (a ``__getattr__`` fallback for the
    rest): one attribute hop each, ~0.1 us.
    """

    __slots__ = ("_leader",)

    def __init__(self, leader: DmpPredictor) -> None:
        self._leader = leader

    z = property(lambda self: self._leader.osc.z)
    ku = property(lambda self: self._leader.osc.ku)
    tau = property(lambda self: self._leader.osc.tau)
    omega = property(lambda self: self._leader.osc.omega)
    period = property(lambda self: self._leader.osc.period)
    phi = property(lambda self: self._leader.osc.phi)

    def __getattr__(self, name: str):
        return getattr(self._leader.osc, name)

    def step(self, dt: float) -> float:  # the leader has advanced this tick already
        return self._leader.osc.phi

    def set_period(self, period: float) -> None:  # the leader's own gait event does it
        pass

    def reset_phase(self, phi: float = 0.0) -> None:
        pass


class JointPredictor:
    """One rhythmic DMP (the lead's DmpPredictor) per joint, all on one shared phase (eq. 12).

    The first joint's predictor is the leader: its oscillator (its phase
    object) advances once per tick and is reset at heel strike; every other
    joint reads it through a :class:`SharedPhase`.

    Args:
        params: PredictorParams for every joint, or one per joint.
        n_joints: number of joints (default: 2, or ``len(params)``).
        dmp: DMP structure for both joints (default: the lead's DmpParams for the mode).
        dt: control period (s).
        pretrain: optional ``(pattern, period)``: pattern of shape (N, M) (rad,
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
        n_joints: int | None = None,
    ) -> None:
        if params is None or isinstance(params, PredictorParams):
            params = (params or PredictorParams(),) * (n_joints or 2)
        params = tuple(params)
        n = n_joints or len(params)
        if len(params) != n or n < 1:
            raise ParameterError(f"{type(self).__name__}.params", params, f"one PredictorParams or one per joint ({n})")
        self.n = n
        self.pretrain = None
        if pretrain is not None:
            pattern, period = pretrain
            pattern = np.asarray(pattern, dtype=float)
            if pattern.ndim != 2 or pattern.shape[0] != n or pattern.shape[1] < 8:
                raise ParameterError("pretrain.pattern", pattern.shape, f"an array of shape ({n}, M), M >= 8")
            self.pretrain = (pattern, float(period))
            params = tuple(p.replace(nominal_period=float(period)) for p in params)
        self.params = params
        self.dt = dt
        self.joints = tuple(DmpPredictor(p, dmp, dt=dt) for p in params)
        self.reset()

    def reset(self) -> None:
        leader, *followers = self.joints
        for j in self.joints:
            j.reset()
        self._share(leader, followers)
        if self.pretrain is not None:
            pattern, period = self.pretrain
            for j, pat in zip(self.joints, pattern):
                j.pretrain(pat, period)
            self._share(leader, followers)

    @staticmethod
    def _share(leader: DmpPredictor, followers) -> None:
        for j in followers:
            j.osc = SharedPhase(leader)

    @property
    def gate_events(self) -> int:
        return sum(j.gate_events for j in self.joints)

    @property
    def cycles_learned(self) -> int:
        return self.joints[0].cycles_learned

    def step(self, state: PlantState, dt: float, gains: Gains) -> Prediction:
        # scalars joint by joint (no per-joint PlantState); the followers read the phase the leader just advanced
        n = self.n
        t, event = state.t, state.gait_event
        xs, vs = _floats(state.theta, n), _floats(state.dtheta, n)
        xhs, vhs, taus = _floats(state.theta_h, n), _floats(state.dtheta_h, n), _floats(state.tau_h, n)
        contact = state.contact
        stances = (state.stance,) * n if contact is None else contact
        leader = self.joints[0]
        phi, th, dth, a = leader._tick(t, xs[0], vs[0], xhs[0], vhs[0], taus[0], event, stances[0], dt, gains)
        hats, dhats, auths = [th], [dth], [a]
        lead = (phi, leader.osc)
        for i in range(1, n):
            _, th, dth, a = self.joints[i]._tick(t, xs[i], vs[i], xhs[i], vhs[i], taus[i], event, stances[i], dt, gains, lead)
            hats.append(th)
            dhats.append(dth)
            auths.append(a)
        return Prediction(phi=phi, omega=leader.osc.omega, theta_hat=np.array(hats), dtheta_hat=np.array(dhats), authority=np.array(auths))

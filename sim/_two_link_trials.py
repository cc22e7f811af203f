"""Two-link trials: the composition of a run, its log and its metrics."""

from __future__ import annotations

import math

import numpy as np

from backend.control.two_link_model import (
    JOINTS,
    TwoLinkParams,
)
from backend.params import ParameterError
from backend.types import Command, PlantState

from .gait import GaitParams, GaitPilot
from .plant import SensorParams
from .two_link import TwoLinkPlant

HUALEX_SPEEDS = (0.4, 0.6, 0.8, 1.0, 1.2)
"""Walking speeds of Sec. 3.2.2 / Table 2 (m/s)."""

LOG_FIELDS = (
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
    "authority",
)
"""Per-joint columns of a TwoLinkLog (each has a hip and a knee row)."""


class TwoLinkLog:
    """Per-tick log of a two-link trial (an Engine sink), preallocated.

    Angles and the interaction torque are the plant's ground truth when the
    plant has one.  ``joint(name, j)`` gives a per-joint column (j = 0 hip, 1 knee);
    ``t``, ``phi``, ``gait_event``, ``stance``, ``fault`` and ``speed`` are scalars per tick.
    """

    SCALARS = ("t", "phi", "gait_event", "stance", "fault", "speed")

    def __init__(self, capacity: int, plant=None) -> None:
        self.joint_data = np.full((len(LOG_FIELDS), 2, capacity), np.nan)
        self.scalar_data = np.full((len(self.SCALARS), capacity), np.nan)
        self.n = 0
        self._plant = plant if hasattr(plant, "truth") else None

    def __call__(self, state: PlantState, pred, cmd: Command, fault: int) -> None:
        n = self.n
        if n >= self.scalar_data.shape[1]:
            return
        tr = self._plant.truth if self._plant is not None else state
        J = self.joint_data
        J[0, :, n] = tr.theta_h
        J[1, :, n] = tr.dtheta_h
        J[2, :, n] = tr.theta
        J[3, :, n] = tr.dtheta
        J[4, :, n] = pred.theta_hat
        J[5, :, n] = pred.dtheta_hat
        J[6, :, n] = tr.tau_h
        J[7, :, n] = cmd.tau_hat_h
        J[8, :, n] = cmd.tau_c
        J[9, :, n] = cmd.tau
        J[10, :, n] = pred.authority
        S = self.scalar_data
        S[0, n] = state.t
        S[1, n] = pred.phi
        S[2, n] = state.gait_event
        S[3, n] = 1.0 if state.stance else 0.0
        S[4, n] = fault
        S[5, n] = self._plant.pilot.speed if self._plant is not None and hasattr(self._plant, "pilot") else np.nan
        self.n = n + 1

    def joint(self, name: str, j: int) -> np.ndarray:
        return self.joint_data[LOG_FIELDS.index(name), j, : self.n]

    def column(self, name: str) -> np.ndarray:
        return self.scalar_data[self.SCALARS.index(name), : self.n]

    def columns(self) -> dict[str, np.ndarray]:
        """Flat CSV columns: t, then ``<field>_<joint>`` for every per-joint field, then the scalars."""
        out = {"t": self.column("t")}
        for j, jn in enumerate(JOINTS):
            for f in LOG_FIELDS:
                out[f"{f}_{jn}"] = self.joint(f, j)
        for s in self.SCALARS[1:]:
            out[s] = self.column(s)
        return out


def two_link_predictor_params(**overrides):
    """The lead's ILC predictor tuned for gait (docs/HUALEX.md): 12 harmonics (as the pilot
    data), gate floors of 0.01 rad and 0.15 rad/s, and a looser prediction-vs-pilot check
    (10x the pattern tolerance, +0.5 rad/s): the anticipating hip prediction leads the pilot by
    up to ~0.04 rad by design, and the 1-DOF tolerances close the gate on it every cycle."""
    from backend.control import PredictorParams

    base = dict(n_harmonics=12, gate_pos_floor=0.01, gate_vel_floor=0.15, gate_pred_k=10.0, gate_pred_vel=0.5, swing_only=True)
    base.update(overrides)
    return PredictorParams(**base)


def two_link_dmp_params(**overrides):
    """DMP structure for gait: features [z, k u] and N kernels (see docs/HUALEX.md)."""
    from backend.control import DmpParams

    base = dict(features="zu", n_kernels=TWO_LINK_KERNELS)
    base.update(overrides)
    return DmpParams(**base)


TWO_LINK_KERNELS = 50
"""Kernels per DMP: with the paper's 25 the fit of the knee's swing peak ripples at 25 per
cycle (~21 Hz at 1 m/s), which the impedance of eq. 12 turns into interaction torque."""


def build_two_link_engine(
    *,
    controller: str = "mip",
    speed: float = 1.0,
    pilot: GaitPilot | None = None,
    model_error: float = 0.2,
    accel: str = "measured",
    leg: TwoLinkParams | None = None,
    sensors: SensorParams | None = None,
    gains=None,
    limits=None,
    predictor=None,
    dmp=None,
    pretrain_speed: float | None = 1.0,
    dt: float = 1e-3,
    substeps: int = 1,
    plant=None,
    sink=None,
):
    """An Engine for the two-link leg walking at ``speed``.

    Args:
        controller: "mip" or "sac".
        speed: walking speed (m/s) of the default gait pilot.
        pilot: a GaitPilot (overrides ``speed``).
        model_error: e in M_hat = (1 - e) M, C_hat = (1 - e) C, B_hat = (1 - e) B;
            G is the design model's (eq. 11).
        accel: "measured" (default: one-step-old finite difference, what a rig
            has) or "implicit" (closed form, simulation only; on this leg the
            knee rings at the Nyquist rate under MIP, docs/HUALEX.md).
        leg: the true leg (default: uniform rods, ``TwoLinkParams()``).
        predictor: PredictorParams (both joints) or a pair (default:
            :func:`two_link_predictor_params`).
        dmp: DmpParams for both joints (default: :func:`two_link_dmp_params`).
        pretrain_speed: the DMPs are pretrained on the normal-walking pattern at
            this speed (None: the lead's nominal sine).
        plant: use this plant instead of building a TwoLinkPlant.
    """
    from backend.control import AccelParams
    from backend.control.two_link import TwoJointPredictor, TwoLinkController
    from backend.engine import Engine
    from backend.safety import Safety

    from .gait import pattern_for_speed, stride_period

    leg = leg if leg is not None else TwoLinkParams()
    if plant is None:
        pilot = pilot if pilot is not None else GaitPilot(GaitParams(speed=speed))
        plant = TwoLinkPlant(pilot, leg, sensors, dt=dt, substeps=substeps)
    if not (isinstance(model_error, (int, float)) and 0.0 <= model_error < 1.0):
        raise ParameterError("model_error", model_error, "in [0, 1)")
    model = leg.scaled(1.0 - model_error) if model_error > 0 else leg
    ctrl = TwoLinkController(model, mode=controller, accel=AccelParams(source=accel), gravity_model=leg, plant=leg, dt=plant.dt)
    pretrain = None
    pp = predictor if predictor is not None else two_link_predictor_params()
    if pretrain_speed is not None:
        gp = getattr(plant, "pilot", None)
        gparams = gp.params if isinstance(gp, GaitPilot) else GaitParams()
        hip, knee = pattern_for_speed(pretrain_speed, gparams.leg_length, gparams.g)
        # the data's 0 % is the marker-based contact; the pilot's phase 0 is the detected heel strike
        shift = gp.heel_strike_phase if isinstance(gp, GaitPilot) else 0.0
        M = hip.size
        k = np.fft.rfftfreq(M, 1.0 / M)
        rot = np.exp(1j * k * shift)
        pattern = np.stack([np.fft.irfft(np.fft.rfft(y) * rot, M) for y in (hip, knee)])
        pretrain = (pattern, stride_period(pretrain_speed, gparams.leg_length, gparams.g))
    pred = TwoJointPredictor(pp, dmp=dmp if dmp is not None else two_link_dmp_params(), dt=plant.dt, pretrain=pretrain)
    return Engine(plant, ctrl, pred, gains=gains, safety=Safety(limits), sink=sink)


def run_two_link(engine, duration: float, progress=None) -> TwoLinkLog:
    """Run ``engine`` offline (lockstep) for ``duration`` seconds into a TwoLinkLog."""
    from .scenarios import run_trial

    return run_trial(engine, duration, progress, log_type=TwoLinkLog)


def _stats(e: np.ndarray, th_h: np.ndarray, tau: np.ndarray) -> dict:
    if e.size == 0:
        return {"rmse": math.nan, "mae": math.nan, "mse": math.nan, "nmse": math.nan, "tau_h_rms": math.nan, "tau_h_peak": math.nan}
    mse = float(np.mean(e * e))
    var = float(np.var(th_h))
    return {
        "rmse": math.sqrt(mse),
        "mae": float(np.mean(np.abs(e))),
        "mse": mse,
        "nmse": mse / var if var > 0 else math.nan,
        "tau_h_rms": float(np.sqrt(np.mean(tau * tau))),
        "tau_h_peak": float(np.max(np.abs(tau))),
    }


def two_link_metrics(log: TwoLinkLog, *, steady_from: int | None = None) -> dict:
    """Per-joint tracking error (theta_h - theta) and interaction torque of a run.

    Returns ``{"hip": {...}, "knee": {...}, "cycles": n}``; each joint has the
    whole-run figures (rmse, mae, mse, nmse = mse / var(theta_h), tau_h_rms,
    tau_h_peak) and, over the steady state (from gait cycle ``steady_from``,
    default: the second half of the complete cycles), ``steady``, ``steady_swing``
    and ``steady_stance`` dicts of the same figures.
    """
    t = log.column("t")
    ev = np.flatnonzero(log.column("gait_event") > 0)
    stance = log.column("stance") > 0.5
    n_cycles = max(0, len(ev) - 1)
    k0 = (n_cycles // 2) if steady_from is None else min(steady_from, max(0, n_cycles - 1))
    a = ev[k0] if n_cycles else 0
    b = ev[-1] if n_cycles else len(t)
    sel = np.zeros(len(t), dtype=bool)
    sel[a:b] = True
    out: dict = {"cycles": n_cycles, "steady_from_cycle": int(k0), "steady_t": [float(t[a]), float(t[b - 1]) if b > 0 else 0.0]}
    for j, jn in enumerate(JOINTS):
        th_h, th, tau = log.joint("theta_h", j), log.joint("theta", j), log.joint("tau_h", j)
        e = th_h - th
        d = _stats(e, th_h, tau)
        d["steady"] = _stats(e[sel], th_h[sel], tau[sel])
        d["steady_swing"] = _stats(e[sel & ~stance], th_h[sel & ~stance], tau[sel & ~stance])
        d["steady_stance"] = _stats(e[sel & stance], th_h[sel & stance], tau[sel & stance])
        out[jn] = d
    return out

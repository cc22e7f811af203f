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

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from backend.control.two_link_model import (
    HIP_OFFSET,
    JOINTS,
    TwoLinkParams,
    _terms,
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
from backend.params import ParameterError
from backend.types import Command, PlantState

from .gait import GaitParams, GaitPilot
from .plant import SensorParams, check_timing, delayed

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


def _accel(p: TwoLinkParams, t1, t2, d1, d2, u1, u2, kc, kb):
    """q'' of eq. 9 with the coupling's state-dependent part (-kc q - kb q') folded in."""
    M11, M12, M22, C1, C2, G1, G2 = _terms(p, t1, t2, d1, d2)
    r1 = u1 - kc * t1 - (kb + p.B1) * d1 - C1 - G1
    r2 = u2 - kc * t2 - (kb + p.B2) * d2 - C2 - G2
    det = M11 * M22 - M12 * M12
    return (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det


def rk4_step(p: TwoLinkParams, t: float, q: tuple, dq: tuple, tau: tuple, h: float, pilot=None):
    """One RK4 step of eq. 9 (+ eq. 13) in paper coordinates with ``tau`` (paper coordinates) held.

    Args:
        q, dq, tau: pairs of floats (theta1, theta2), ...
        pilot: None (free leg) or an object with ``sample(t) -> (hip, knee, dhip, dknee)``
            in joint coordinates (:class:`sim.gait.GaitPilot`).
    Returns:
        (q, dq) at t + h as pairs of floats.
    """
    t1, t2 = q
    d1, d2 = dq
    h2 = 0.5 * h
    if pilot is None:
        kc = kb = 0.0
        u = ((tau[0], tau[1]),) * 3
    else:
        kc, kb = p.k_c, p.k_b
        us = []
        for ts in (t, t + h2, t + h):
            hh, kk, dh, dk = pilot.sample(ts)
            # the pilot in paper coordinates: theta1 = hip - pi/2, theta2 = -knee
            us.append((tau[0] + kc * (hh - HIP_OFFSET) + kb * dh, tau[1] - kc * kk - kb * dk))
        u = us
    a1, b1 = _accel(p, t1, t2, d1, d2, *u[0], kc, kb)
    x1, x2, v1, v2 = t1 + h2 * d1, t2 + h2 * d2, d1 + h2 * a1, d2 + h2 * b1
    a2, b2 = _accel(p, x1, x2, v1, v2, *u[1], kc, kb)
    y1, y2, w1, w2 = t1 + h2 * v1, t2 + h2 * v2, d1 + h2 * a2, d2 + h2 * b2
    a3, b3 = _accel(p, y1, y2, w1, w2, *u[1], kc, kb)
    z1, z2, s1, s2 = t1 + h * w1, t2 + h * w2, d1 + h * a3, d2 + h * b3
    a4, b4 = _accel(p, z1, z2, s1, s2, *u[2], kc, kb)
    h6 = h / 6.0
    return (
        (t1 + h6 * (d1 + 2.0 * v1 + 2.0 * w1 + s1), t2 + h6 * (d2 + 2.0 * v2 + 2.0 * w2 + s2)),
        (d1 + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4), d2 + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)),
    )


@dataclass(slots=True)
class TwoLinkTruth:
    """Ground truth of the last read, joint coordinates (a rig has no such thing)."""

    t: float
    theta: np.ndarray
    dtheta: np.ndarray
    theta_h: np.ndarray
    dtheta_h: np.ndarray
    tau_h: np.ndarray
    stance: bool


class TwoLinkPlant:
    """The simulated two-link leg with its walking pilot, behind the Plant interface.

    States and torques at the interface are in joint coordinates (hip, knee
    flexion), arrays of shape (2,).  ``read`` integrates from the plant's time
    to ``t`` with the last written torque held, in ``substeps`` RK4 steps per
    control period; the exoskeleton starts strapped to the pilot.  A gait event
    is raised on the tick the pilot's foot touches down (swing -> stance of the
    simulated foot contact) and on the first tick.

    Args:
        pilot: a :class:`sim.gait.GaitPilot` (default: 1.0 m/s).
        leg: physical parameters (default: ``TwoLinkParams()``, uniform rods).
        sensors: sensor model (default: ideal).
        dt: control period (s).
        substeps: RK4 steps per control period.
    """

    def __init__(
        self,
        pilot: GaitPilot | None = None,
        leg: TwoLinkParams | None = None,
        sensors: SensorParams | None = None,
        *,
        dt: float = 1e-3,
        substeps: int = 1,
    ) -> None:
        check_timing("TwoLinkPlant", dt, substeps)
        self.pilot = pilot if pilot is not None else GaitPilot(GaitParams())
        self.leg = leg if leg is not None else TwoLinkParams()
        self.sensors = sensors if sensors is not None else SensorParams()
        self.dt = float(dt)
        self.substeps = substeps
        self.start()

    # -- Plant interface -------------------------------------------------------
    def start(self) -> None:
        h, k, dh, dk = self.pilot.sample(0.0)
        self._t = 0.0
        self._q = (h - HIP_OFFSET, -k)
        self._dq = (dh, -dk)
        self._tau = (0.0, 0.0)
        self._stance = self.pilot.contact(0.0)
        self._first = True
        self._rng = np.random.default_rng(self.sensors.seed)
        self._delay: deque[PlantState] = deque()
        self.saturated_ticks = 0
        z = np.zeros(2)
        self.truth = TwoLinkTruth(0.0, np.array([h, k]), np.array([dh, dk]), np.array([h, k]), np.array([dh, dk]), z, self._stance)

    def read(self, t: float, dt: float) -> PlantState:
        if t > self._t:
            n = max(1, round((t - self._t) / self.dt)) * self.substeps
            h = (t - self._t) / n
            q, dq, t0 = self._q, self._dq, self._t
            leg, tau, pilot = self.leg, self._tau, self.pilot
            for i in range(n):
                q, dq = rk4_step(leg, t0 + i * h, q, dq, tau, h, pilot)
            self._q, self._dq, self._t = q, dq, t
        return self._measure()

    def write(self, cmd: Command) -> None:
        if not cmd.enable:
            self._tau = (0.0, 0.0)
            return
        tau = np.broadcast_to(np.asarray(cmd.tau, dtype=float), (2,))
        lim = self.sensors.torque_limit
        if lim > 0.0 and np.any(np.abs(tau) > lim):
            tau = np.clip(tau, -lim, lim)
            self.saturated_ticks += 1
        self._tau = (float(tau[0]), -float(tau[1]))  # joint -> paper coordinates

    def stop(self) -> None:
        self._tau = (0.0, 0.0)

    # -- sensors ---------------------------------------------------------------
    def _measure(self) -> PlantState:
        t = self._t
        x = np.array([self._q[0] + HIP_OFFSET, -self._q[1]])
        v = np.array([self._dq[0], -self._dq[1]])
        hh, kk, dh, dk = self.pilot.sample(t)
        xh, vh = np.array([hh, kk]), np.array([dh, dk])
        leg = self.leg
        tau_h = leg.k_c * (xh - x) + leg.k_b * (vh - v)
        stance = self.pilot.contact(t)
        event = 1 if (self._first or (stance and not self._stance)) else 0
        self._first = False
        self._stance = stance
        self.truth = TwoLinkTruth(t, x, v, xh, vh, tau_h, stance)
        s = self.sensors
        xm, vm, taum = x, v, tau_h
        if s.encoder_counts:
            qz = 2.0 * math.pi / s.encoder_counts
            xm = np.round(x / qz) * qz
        if s.velocity_noise:
            vm = v + s.velocity_noise * self._rng.standard_normal(2)
        if s.torque_noise:
            taum = tau_h + s.torque_noise * self._rng.standard_normal(2)
        state = PlantState(t=t, theta=xm, dtheta=vm, theta_h=xh, dtheta_h=vh, tau_h=taum, gait_event=event, stance=stance)
        return delayed(self._delay, state, s.delay_ticks)

    def energy(self) -> float:
        """Mechanical energy of the exoskeleton leg now (J)."""
        return energy(self._q, self._dq, self.leg)

    def describe(self) -> dict:
        return {
            "leg": self.leg.to_dict(),
            "sensors": self.sensors.to_dict(),
            "pilot": self.pilot.describe(),
            "dt": self.dt,
            "substeps": self.substeps,
            "integrator": "RK4, torque held over the control period",
            "coordinates": "joint: hip flexion = theta1 + pi/2, knee flexion = -theta2 (rad)",
        }


# --- trials: the composition of a two-link run, its log and its metrics ---------------------------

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


# --- URDF: the legs as a standard robot description (assets/urdf) -----------------------------------

URDF_DIR = __import__("pathlib").Path(__file__).resolve().parent.parent / "assets" / "urdf"


def _box_link(name: str, mass: float, com_z: float, I_perp: float, length: float, width: float, rgba: str) -> str:
    izz = mass * width * width / 6.0
    return f"""  <link name="{name}">
    <inertial>
      <origin xyz="0 0 {-com_z:.9g}" rpy="0 0 0"/>
      <mass value="{mass:.9g}"/>
      <inertia ixx="{I_perp:.9g}" ixy="0" ixz="0" iyy="{I_perp:.9g}" iyz="0" izz="{izz:.9g}"/>
    </inertial>
    <visual>
      <origin xyz="0 0 {-0.5 * length:.9g}" rpy="0 0 0"/>
      <geometry><box size="{width:.9g} {width:.9g} {length:.9g}"/></geometry>
      <material name="{name}_material"><color rgba="{rgba}"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 {-0.5 * length:.9g}" rpy="0 0 0"/>
      <geometry><box size="{width:.9g} {width:.9g} {length:.9g}"/></geometry>
    </collision>
  </link>
"""


def two_link_urdf(p: TwoLinkParams | None = None) -> str:
    """URDF of the two-link leg: base (pelvis) -> hip -> thigh -> knee -> shank -> ankle frame.

    URDF frame: x forward, y left, z up; the leg hangs along -z.  The hip axis
    is -y (positive = flexion, thigh forward), the knee axis +y (positive =
    flexion, shank back), matching the joint coordinates of the simulator.
    Inertias are about each link's centre of mass (I_i of TwoLinkParams about
    the axes across the link).
    """
    p = p if p is not None else TwoLinkParams()
    return f"""<?xml version="1.0"?>
<!-- Generated by sim.two_link.two_link_urdf(TwoLinkParams()); edit the parameters, not this file. -->
<robot name="mipexo_two_link_leg">
  <link name="base"/>
  <joint name="hip" type="revolute">
    <parent link="base"/>
    <child link="thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.8" upper="1.6" effort="200" velocity="20"/>
    <dynamics damping="{p.B1:.9g}" friction="0"/>
  </joint>
{_box_link("thigh", p.m1, p.c1, p.I1, p.l1, p.width, "0.75 0.75 0.8 1")}  <joint name="knee" type="revolute">
    <parent link="thigh"/>
    <child link="shank"/>
    <origin xyz="0 0 {-p.l1:.9g}" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="2.2" effort="200" velocity="20"/>
    <dynamics damping="{p.B2:.9g}" friction="0"/>
  </joint>
{_box_link("shank", p.m2, p.c2, p.I2, p.l2, p.width, "0.6 0.6 0.7 1")}  <joint name="ankle_frame" type="fixed">
    <parent link="shank"/>
    <child link="ankle"/>
    <origin xyz="0 0 {-p.l2:.9g}" rpy="0 0 0"/>
  </joint>
  <link name="ankle"/>
</robot>
"""


def leg_1dof_urdf(leg=None, width: float = 0.03) -> str:
    """URDF of the 1-DOF leg of eq. 8 (sim.leg.LegParams): one bar about one end, axis +y
    (the rotation the console's 1-DOF view draws for positive theta).

    The inertia about the centre of mass is J - m l^2 across the bar.
    """
    from .leg import LegParams

    leg = leg if leg is not None else LegParams()
    I_com = leg.J - leg.m * leg.l * leg.l
    return f"""<?xml version="1.0"?>
<!-- Generated by sim.two_link.leg_1dof_urdf(LegParams()); edit the parameters, not this file. -->
<robot name="mipexo_leg_1dof">
  <link name="base"/>
  <joint name="joint" type="revolute">
    <parent link="base"/>
    <child link="link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="50" velocity="20"/>
    <dynamics damping="{leg.B:.9g}" friction="0"/>
  </joint>
{_box_link("link", leg.m, leg.l, I_com, leg.length, width, "0.75 0.75 0.8 1")}</robot>
"""

"""The trial log: one Engine sink for a leg of any number of joints, its columns named after the joints.

Per tick the log keeps the scalars :data:`SCALARS` and, for every joint, the
quantities :data:`JOINT_FIELDS`.  Column names follow the leg description:

* a 1-DOF leg's joint quantities carry no suffix: ``theta_h, theta, ...`` (the
  ``mipexo simulate`` CSV of Table 1, ``backend.types.SAMPLE_FIELDS``);
* a leg of N > 1 joints names them ``<field>_<joint>``: ``theta_h_hip``,
  ``tau_h_knee``, ``theta_left_hip`` ...

With a simulated plant the angles and the interaction torque are its ground
truth (``plant.truth``); otherwise what the plant reported.
"""

from __future__ import annotations

import math

import numpy as np

from backend.types import SAMPLE_FIELDS, Command, PlantState, Prediction

__all__ = ["TrialLog", "SCALARS", "JOINT_FIELDS", "joint_columns"]

SCALARS: tuple[str, ...] = ("t", "phi", "gait_event", "stance", "fault", "speed")
"""Per-tick scalars: time (s), predictor phase (rad), gait event (0/1), foot contact (0/1), fault code, walking speed (m/s, NaN without a walking pilot)."""

JOINT_FIELDS: tuple[str, ...] = (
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
"""Per-joint quantities (rad, rad/s, N·m; authority in [0, 1])."""

_NAN = float("nan")


def joint_columns(joints: tuple[str, ...], fields: tuple[str, ...] = JOINT_FIELDS) -> list[str]:
    """Column names of the per-joint ``fields``: unsuffixed for one joint, ``<field>_<joint>`` joint by joint otherwise."""
    if len(joints) == 1:
        return list(fields)
    return [f"{f}_{j}" for j in joints for f in fields]


class TrialLog:
    """Per-tick log of a trial (an Engine sink).

    Args:
        capacity: ticks kept (later ticks are dropped).
        plant: the plant (its ground truth and pilot are read when it has them).
        joints: joint names (default: the plant's ``dynamics.joints``, else one joint).
    """

    def __init__(self, capacity: int, plant=None, *, joints: tuple[str, ...] | None = None) -> None:
        if joints is None:
            dyn = getattr(plant, "dynamics", None)
            joints = tuple(dyn.joints) if dyn is not None else ("joint",)
        self.joints = tuple(joints)
        self.n_joints = len(self.joints)
        self.capacity = capacity
        self._rows: list[tuple] = []  # appending a tuple is ~4x cheaper than numpy stores
        self._data: np.ndarray | None = None
        self._truth_of = plant if hasattr(plant, "truth") else None
        pilot = getattr(plant, "pilot", None)
        self._pilot = pilot if pilot is not None and hasattr(type(pilot), "speed") else None
        n = self.n_joints
        self._index = {s: i for i, s in enumerate(SCALARS)}
        for k, f in enumerate(JOINT_FIELDS):
            for j in range(n):
                self._index[(f, j)] = len(SCALARS) + k * n + j

    @property
    def n(self) -> int:
        return len(self._rows)

    def __call__(self, state: PlantState, pred: Prediction, cmd: Command, fault: int) -> None:
        rows = self._rows
        if len(rows) >= self.capacity:
            return
        tr = self._truth_of.truth if self._truth_of is not None else state
        speed = self._pilot.speed if self._pilot is not None else _NAN
        stance = 1.0 if state.stance else 0.0
        if self.n_joints == 1:
            rows.append(
                (
                    state.t, pred.phi, state.gait_event, stance, fault, speed,
                    tr.theta_h, tr.dtheta_h, tr.theta, tr.dtheta, pred.theta_hat, pred.dtheta_hat,
                    tr.tau_h, cmd.tau_hat_h, cmd.tau_c, cmd.tau, pred.authority,
                )
            )
        else:
            n = self.n_joints
            row = [state.t, pred.phi, state.gait_event, stance, fault, speed]
            for v in (tr.theta_h, tr.dtheta_h, tr.theta, tr.dtheta, pred.theta_hat, pred.dtheta_hat, tr.tau_h, cmd.tau_hat_h, cmd.tau_c, cmd.tau, pred.authority):
                row += _per_joint(v, n)
            rows.append(tuple(row))
        self._data = None

    @property
    def data(self) -> np.ndarray:
        """(len(SCALARS) + len(JOINT_FIELDS) * N, n) array of the ticks so far."""
        if self._data is None or self._data.shape[1] != len(self._rows):
            width = len(SCALARS) + len(JOINT_FIELDS) * self.n_joints
            self._data = np.array(self._rows, dtype=float).reshape(-1, width).T
        return self._data

    def joint(self, name: str, j: int) -> np.ndarray:
        """Per-joint column ``name`` of joint ``j`` (0-based, in the leg's joint order)."""
        return self.data[self._index[(name, j)]]

    def column(self, name: str) -> np.ndarray:
        """A scalar column, or (1-DOF leg) a joint quantity by its unsuffixed name, or ``<field>_<joint>``."""
        i = self._index.get(name)
        if i is not None:
            return self.data[i]
        if self.n_joints == 1 and name in JOINT_FIELDS:
            return self.data[self._index[(name, 0)]]
        for j, jn in enumerate(self.joints):
            if name.endswith("_" + jn) and name[: -len(jn) - 1] in JOINT_FIELDS:
                return self.data[self._index[(name[: -len(jn) - 1], j)]]
        raise KeyError(name)

    def columns(self) -> dict[str, np.ndarray]:
        """Every column by name: the 1-DOF leg in ``SAMPLE_FIELDS`` order (its CSV), else t, per joint, then the scalars."""
        if self.n_joints == 1:
            out = {k: self.column(k) for k in SAMPLE_FIELDS}
            out["stance"] = self.column("stance")
            out["speed"] = self.column("speed")
            return out
        out = {"t": self.column("t")}
        for j, jn in enumerate(self.joints):
            for f in JOINT_FIELDS:
                out[f"{f}_{jn}"] = self.joint(f, j)
        for s in SCALARS[1:]:
            out[s] = self.column(s)
        return out


def _per_joint(v, n: int) -> list:
    if isinstance(v, (int, float)):
        return [float(v)] * n
    out = np.asarray(v, dtype=float).tolist()
    return out if len(out) == n else [math.nan] * n

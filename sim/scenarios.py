"""The paper's experiments as data, and the composition of an offline trial.

``build_engine`` wires a SimPlant (or any plant), a predictor and a controller
into an :class:`~backend.engine.Engine`; ``run_trial`` runs it in lockstep into a
:class:`TickLog`; ``metrics`` computes the figures of Table 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from backend.control import AccelParams, DmpParams, LegModel, MipController, PredictorParams, predictor_for
from backend.engine import Engine
from backend.gains import Gains, GainStore
from backend.params import ParameterError
from backend.plant import Plant
from backend.safety import Safety, SafetyLimits
from backend.types import SAMPLE_FIELDS, Command, PlantState, Prediction

from .leg import LegParams
from .pilots import MultiPilot, SinePilot, make_pilot
from .plant import SensorParams, SimPlant

__all__ = ["build_engine", "parse_overrides", "OVERRIDABLE", "TickLog", "run_trial", "metrics", "Condition", "TABLE1", "PAPER_TABLE1"]

_COL = {name: i for i, name in enumerate(SAMPLE_FIELDS)}


class TickLog:
    """Per-tick columns of SAMPLE_FIELDS in preallocated arrays (an Engine sink).

    With a simulated plant the angles and the interaction torque are its ground
    truth (``plant.truth``); otherwise what the plant reported.
    """

    def __init__(self, capacity: int, plant: Plant | None = None) -> None:
        self.capacity = capacity
        self._rows: list[tuple] = []  # appending a tuple is ~4x cheaper than 15 numpy stores
        self._data: np.ndarray | None = None
        self._truth_of = plant if hasattr(plant, "truth") else None

    @property
    def n(self) -> int:
        return len(self._rows)

    def __call__(self, state: PlantState, pred: Prediction, cmd: Command, fault: int) -> None:
        rows = self._rows
        if len(rows) >= self.capacity:
            return
        tr = self._truth_of.truth if self._truth_of is not None else state
        rows.append(
            (
                state.t, tr.theta_h, tr.dtheta_h, tr.theta, tr.dtheta, pred.theta_hat, pred.dtheta_hat,
                tr.tau_h, cmd.tau_hat_h, cmd.tau_c, cmd.tau, pred.phi, pred.authority, state.gait_event, fault,
            )
        )
        self._data = None

    @property
    def data(self) -> np.ndarray:
        """(len(SAMPLE_FIELDS), n) array of the ticks so far."""
        if self._data is None or self._data.shape[1] != len(self._rows):
            self._data = np.array(self._rows, dtype=float).reshape(-1, len(SAMPLE_FIELDS)).T
        return self._data

    def column(self, name: str) -> np.ndarray:
        return self.data[_COL[name]]

    def columns(self) -> dict[str, np.ndarray]:
        return {k: self.column(k) for k in SAMPLE_FIELDS}


def build_engine(
    *,
    controller: str = "mip",
    predictor: str | PredictorParams = "robust",
    accel: str | AccelParams = "measured",
    pilot: str | SinePilot | MultiPilot = "sine",
    model_error: float = 0.0,
    leg: LegParams | None = None,
    sensors: SensorParams | None = None,
    gains: Gains | GainStore | None = None,
    limits: SafetyLimits | None = None,
    dt: float = 1e-3,
    substeps: int = 1,
    plant: Plant | None = None,
    sink=None,
    learn_async=None,
    dmp: DmpParams | None = None,
) -> Engine:
    """An Engine for the 1-DOF leg.

    Args:
        controller: "mip" or "sac".
        predictor: "robust" (default), "ilc" or "paper", or full PredictorParams.
        accel: "measured" (default) or "implicit" (simulation only), or AccelParams.
        pilot: "sine", "multi" or a pilot object (for the simulated plant).
        model_error: e in J_hat = (1 - e) J, B_hat = (1 - e) B.
        leg: the true leg (default: the paper's aluminium bar); the controller's
            model is derived from it with ``model_error``.
        sensors: sensor model of the simulated plant.
        plant: use this plant instead of building a SimPlant (a CAN rig);
            ``leg`` then only describes the controller's model.
        sink: per-tick telemetry consumer.
    """
    leg = leg if leg is not None else LegParams()
    if plant is None:
        pilot_obj = make_pilot(pilot) if isinstance(pilot, str) else pilot
        plant = SimPlant(pilot_obj, leg, sensors, dt=dt, substeps=substeps)
    accel_p = AccelParams(source=accel) if isinstance(accel, str) else accel
    pred_p = PredictorParams(mode=predictor) if isinstance(predictor, str) else predictor
    model = LegModel.with_error(leg.J, leg.B, leg.mgl, model_error)
    ctrl = MipController(model, mode=controller, accel=accel_p, dt=plant.dt, plant_J=leg.J, plant_B=leg.B)
    pred = predictor_for(pred_p, dmp, dt=plant.dt, learn_async=learn_async)
    safety = Safety(limits)
    return Engine(plant, ctrl, pred, gains=gains, safety=safety, sink=sink)


OVERRIDABLE = {
    "leg": LegParams,
    "sensors": SensorParams,
    "gains": Gains,
    "predictor": PredictorParams,
    "dmp": DmpParams,
    "accel": AccelParams,
    "limits": SafetyLimits,
}


def parse_overrides(items: list[str], base: dict | None = None) -> dict:
    """``["leg.J=0.03", "gains.alpha=50", "predictor.gate=false"]`` -> {section: validated params}.

    Values are parsed by the field's declared kind; unknown sections or fields and
    out-of-range values raise ParameterError naming them.
    """
    from backend.params import spec

    out = dict(base or {})
    changes: dict[str, dict] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot:
            raise ParameterError("--set", item, "SECTION.FIELD=VALUE, SECTION one of " + ", ".join(OVERRIDABLE))
        if section not in OVERRIDABLE:
            raise ParameterError(f"--set {section}", item, "a section among " + ", ".join(OVERRIDABLE))
        fields = dict(spec(OVERRIDABLE[section]))
        if name not in fields:
            raise ParameterError(f"{OVERRIDABLE[section].__name__}.{name}", raw, "a known field: " + ", ".join(fields))
        kind = fields[name]["kind"]
        raw = raw.strip()
        try:
            if kind is bool:
                if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                value = raw.lower() in ("true", "1", "yes")
            elif kind is int:
                value = int(raw)
            elif kind is float:
                value = float(raw)
            else:
                value = raw
        except ValueError:
            raise ParameterError(f"{OVERRIDABLE[section].__name__}.{name}", raw, f"a {kind.__name__}") from None
        changes.setdefault(section, {})[name] = value
    for section, ch in changes.items():
        current = out.get(section)
        out[section] = current.replace(**ch) if current is not None else OVERRIDABLE[section](**ch)
    return out


def run_trial(engine: Engine, duration: float, progress: Callable[[int], None] | None = None, *, log_type=None):
    """Run ``engine`` offline for ``duration`` seconds into a TickLog (or ``log_type(capacity, plant)``)."""
    n = int(round(duration / engine.dt)) + 1
    log = (log_type or TickLog)(n, engine.plant)
    user_sink = engine.sink
    if user_sink is None:
        engine.sink = log
    else:
        def both(*a):
            log(*a)
            user_sink(*a)

        engine.sink = both
    engine.start()
    try:
        engine.run_lockstep(n, progress)
    finally:
        engine.stop()
        engine.sink = user_sink
    return log


def _stats(e: np.ndarray, theta_h: np.ndarray, tau_h: np.ndarray) -> dict[str, float]:
    mse = float(np.mean(e * e))
    var = float(np.var(theta_h))
    return {
        "rmse": math.sqrt(mse),
        "mae": float(np.mean(np.abs(e))),
        "mse": mse,
        "nmse": mse / var if var > 0 else math.nan,
        "tau_h_rms": float(np.sqrt(np.mean(tau_h * tau_h))),
        "tau_h_peak": float(np.max(np.abs(tau_h))),
    }


def metrics(log: TickLog) -> dict:
    """Table 1 figures of one run: whole run, steady state (last half of the cycles), per cycle.

    Keys: rmse, mae, mse, nmse (= mse / var(theta_h)), tau_h_rms, tau_h_peak,
    rmse_steady, tau_h_rms_steady, cycles (list of {rmse, tau_h_peak, start, end}).
    """
    th_h, th, tau_h = log.column("theta_h"), log.column("theta"), log.column("tau_h")
    t = log.column("t")
    e = th_h - th
    out = _stats(e, th_h, tau_h)
    starts = np.flatnonzero(log.column("gait_event") > 0)
    bounds = list(starts) + [len(t)]
    cycles = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a < 2:
            continue
        seg = e[a:b]
        cycles.append(
            {
                "start": float(t[a]),
                "end": float(t[b - 1]),
                "rmse": float(np.sqrt(np.mean(seg * seg))),
                "tau_h_peak": float(np.max(np.abs(tau_h[a:b]))),
                "tau_h_rms": float(np.sqrt(np.mean(tau_h[a:b] ** 2))),
            }
        )
    # a trailing fragment shorter than half a cycle is not a gait cycle
    if len(cycles) > 1 and (cycles[-1]["end"] - cycles[-1]["start"]) < 0.5 * (cycles[-2]["end"] - cycles[-2]["start"]):
        cycles.pop()
    out["cycles"] = cycles
    half = len(cycles) // 2
    if cycles:
        a = np.searchsorted(t, cycles[half]["start"])
        b = np.searchsorted(t, cycles[-1]["end"], side="right")
        seg = e[a:b]
        out["rmse_steady"] = float(np.sqrt(np.mean(seg * seg)))
        out["tau_h_rms_steady"] = float(np.sqrt(np.mean(tau_h[a:b] ** 2)))
    else:
        out["rmse_steady"] = out["rmse"]
        out["tau_h_rms_steady"] = out["tau_h_rms"]
    return out


@dataclass(frozen=True)
class Condition:
    """One column of Table 1."""

    name: str
    pilot: str
    model_error: float
    duration: float


# 10 gait cycles on `sine`; one pass of the 9-cycle `multi` pattern.
TABLE1: tuple[Condition, ...] = (
    Condition("exact model, sine", "sine", 0.0, 10.0),
    Condition("different angular frequency (multi)", "multi", 0.0, MultiPilot().duration()),
    Condition("10% model error, sine", "sine", 0.1, 10.0),
    Condition("20% model error, sine", "sine", 0.2, 10.0),
)

# "nMSE (rad)" of Table 1 and Figs. 7-9 (the exact-model sine figure is Fig. 7's).
PAPER_TABLE1: dict[str, dict[str, float]] = {
    "exact model, sine": {"mip": 0.002, "sac": 0.015},
    "different angular frequency (multi)": {"mip": 0.005, "sac": 0.045},
    "10% model error, sine": {"mip": 0.013, "sac": 0.114},
    "20% model error, sine": {"mip": 0.032, "sac": 0.295},
}

"""The paper's experiments as data, and the composition of an offline trial, for any leg of the registry.

``build_engine`` wires a SimPlant (or any plant), a predictor and a controller
into an :class:`~backend.engine.Engine` from the leg's description
(:mod:`sim.legs`); ``run_trial`` runs it in lockstep into a
:class:`~sim.log.TrialLog`; ``metrics`` (:mod:`sim.metrics`) computes the
figures of Table 1 (or, per joint, of Table 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from backend.control import (
    AccelParams,
    DmpParams,
    LegModel,
    MipController,
    PredictorParams,
    predictor_for,
)
from backend.engine import Engine
from backend.gains import Gains, GainStore
from backend.params import ParameterError
from backend.plant import Plant
from backend.safety import Safety, SafetyLimits

from .leg import LegParams
from .legs import LEGS, leg_spec
from .log import TrialLog
from .metrics import metrics
from .pilots import MultiPilot
from .plant import SensorParams, SimPlant

__all__ = ["build_engine", "parse_overrides", "OVERRIDABLE", "TickLog", "run_trial", "metrics", "Condition", "TABLE1", "PAPER_TABLE1"]

TickLog = TrialLog
"""The trial log of the 1-DOF leg is the one :class:`sim.log.TrialLog` (columns ``SAMPLE_FIELDS``)."""


def build_engine(
    *,
    controller: str = "mip",
    predictor: str | PredictorParams | tuple | None = None,
    accel: str | AccelParams = "measured",
    pilot=None,
    model_error: float | None = None,
    leg=None,
    sensors: SensorParams | None = None,
    gains: Gains | GainStore | None = None,
    limits: SafetyLimits | None = None,
    dt: float = 1e-3,
    substeps: int = 1,
    plant: Plant | None = None,
    sink=None,
    learn_async=None,
    dmp: DmpParams | None = None,
    speed: float = 1.0,
    pretrain_speed: float | None = 1.0,
) -> Engine:
    """An Engine for any leg of the registry (:mod:`sim.legs`).

    Args:
        controller: "mip" or "sac".
        predictor: "robust" (default of the 1-DOF leg), "ilc" (default of N > 1 joints)
            or "paper", or full PredictorParams (N > 1 joints: one for all or one per joint).
        accel: "measured" (default) or "implicit" (simulation only), or AccelParams.
        pilot: a pilot name the leg accepts ("sine", "multi"; "gait") or a pilot
            object (for the simulated plant); default: the leg's first.
        model_error: e in J_hat = (1 - e) J, B_hat = (1 - e) B (N joints: M_hat,
            C_hat, B_hat; G stays the design model's, eq. 11); default: the leg's study's.
        leg: a registry name ("1dof", "two-link", "bilateral") or the true leg's
            parameters (LegParams: 1-DOF; TwoLinkParams: two-link); the
            controller's model is derived from it with ``model_error``.
        sensors: sensor model of the simulated plant.
        plant: use this plant instead of building a SimPlant (a CAN rig);
            ``leg`` then only describes the controller's model.
        sink: per-tick telemetry consumer.
        speed: walking speed of a default gait pilot (m/s).
        pretrain_speed: walking legs: the DMPs are pretrained on the normal-walking
            pattern at this speed (None: the lead's nominal sine).
    """
    spec, params = _resolve_leg(leg)
    e = spec.model_error if model_error is None else model_error
    if not (isinstance(e, (int, float)) and 0.0 <= e < 1.0):
        raise ParameterError("model_error", e, "in [0, 1)")
    if plant is None:
        pilot_obj = spec.make_pilot(pilot, speed=speed) if pilot is None or isinstance(pilot, str) else pilot
        plant = SimPlant(pilot_obj, params, sensors, dt=dt, substeps=substeps, dynamics=spec.dynamics)
    accel_p = AccelParams(source=accel) if isinstance(accel, str) else accel
    if predictor is None:
        predictor = "robust" if spec.chains == 0 else "ilc"
    if spec.chains == 0:
        pred_p = PredictorParams(mode=predictor) if isinstance(predictor, str) else predictor
        model = LegModel.with_error(params.J, params.B, params.mgl, e)
        ctrl = MipController(model, mode=controller, accel=accel_p, dt=plant.dt, plant_J=params.J, plant_B=params.B)
        pred = predictor_for(pred_p, dmp, dt=plant.dt, learn_async=learn_async)
    else:
        ctrl, pred = _compose_joints(spec, params, plant, controller=controller, predictor=predictor, accel=accel_p, model_error=e, dmp=dmp, learn_async=learn_async, pretrain_speed=pretrain_speed)
    return Engine(plant, ctrl, pred, gains=gains, safety=Safety(limits), sink=sink)


def _resolve_leg(leg):
    """(LegSpec, plant parameters) of ``leg``: a registry name, a parameter set, or None (the 1-DOF leg)."""
    from backend.control.two_link_model import TwoLinkParams

    if leg is None:
        leg = "1dof"
    if isinstance(leg, str):
        spec = leg_spec(leg)
        return spec, spec.default_params()
    if isinstance(leg, TwoLinkParams):
        return leg_spec("two-link"), leg
    if isinstance(leg, LegParams):
        return leg_spec("1dof"), leg
    raise ParameterError("leg", leg, "a leg name (" + ", ".join(LEGS) + "), LegParams or TwoLinkParams")


def _compose_joints(spec, leg, plant, *, controller, predictor, accel, model_error, dmp, learn_async, pretrain_speed):
    """Eq. 11-12 per joint: the N-joint controller and N DMPs on one shared phase, pretrained on normal walking."""
    from backend.control.joints import ChainModel, JointController, JointPredictor

    from .gait import GaitParams, pattern_for_speed, stride_period
    from .two_link import two_link_dmp_params, two_link_predictor_params

    def chained(p):
        return p if spec.chains == 1 else ChainModel(p, spec.chains)

    model = leg.scaled(1.0 - model_error) if model_error > 0 else leg
    ctrl = JointController(chained(model), mode=controller, accel=accel, gravity_model=chained(leg), plant=chained(leg), dt=plant.dt)
    pp = two_link_predictor_params(mode=predictor) if isinstance(predictor, str) else predictor
    if dmp is None:
        dmp = two_link_dmp_params(features="paper" if getattr(pp, "mode", None) == "paper" else "zu")
    pretrain = None
    if pretrain_speed is not None:
        gp = getattr(plant, "pilot", None)
        gparams = getattr(gp, "params", None) if hasattr(gp, "heel_strike_phase") else None
        gparams = gparams if isinstance(gparams, GaitParams) else GaitParams()
        hip, knee = pattern_for_speed(pretrain_speed, gparams.leg_length, gparams.g)
        # the data's 0 % is the marker-based contact; the pilot's phase 0 is the detected heel strike
        shift = gp.heel_strike_phase if hasattr(gp, "heel_strike_phase") else 0.0
        offsets = [c.shift for c in gp.chains] if hasattr(gp, "chains") else [0.0] * spec.chains
        M = hip.size
        k = np.fft.rfftfreq(M, 1.0 / M)
        rows = []
        for off in offsets:
            rot = np.exp(1j * k * (shift + off)) if off else np.exp(1j * k * shift)
            rows += [np.fft.irfft(np.fft.rfft(y) * rot, M) for y in (hip, knee)]
        pretrain = (np.stack(rows), stride_period(pretrain_speed, gparams.leg_length, gparams.g))
    pred = JointPredictor(pp, dmp=dmp, dt=plant.dt, pretrain=pretrain, n_joints=spec.n_joints)
    if learn_async is not None:
        for j in pred.joints:  # per-joint learning off the control thread
            j.learn_async = learn_async
    return ctrl, pred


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
    """Run ``engine`` offline for ``duration`` seconds into a :class:`sim.log.TrialLog` (or ``log_type(capacity, plant)``)."""
    n = int(round(duration / engine.dt)) + 1
    log = (log_type or TrialLog)(n, engine.plant)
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

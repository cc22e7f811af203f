"""Two-link trials: the composition of a run, its log and its metrics."""

from __future__ import annotations

from backend.control.two_link_model import (
    TwoLinkParams,
)

from .gait import GaitPilot
from .log import JOINT_FIELDS, TrialLog
from .metrics import metrics

HUALEX_SPEEDS = (0.4, 0.6, 0.8, 1.0, 1.2)
"""Walking speeds of Sec. 3.2.2 / Table 2 (m/s)."""

LOG_FIELDS = JOINT_FIELDS
"""Per-joint columns of a two-link log (each has a hip and a knee row): the one log's :data:`sim.log.JOINT_FIELDS`."""

TwoLinkLog = TrialLog
"""The two-link trial log is the one :class:`sim.log.TrialLog` (joints hip, knee)."""

two_link_metrics = metrics
"""The two-link figures are the one :func:`sim.metrics.metrics` (per joint: hip, knee)."""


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


def build_two_link_engine(*, controller: str = "mip", speed: float = 1.0, pilot: GaitPilot | None = None, model_error: float = 0.2, accel: str = "measured", leg: TwoLinkParams | None = None, predictor=None, dmp=None, **kwargs):
    """An Engine for the two-link leg walking at ``speed``: :func:`sim.scenarios.build_engine` with ``leg="two-link"``.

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
        kwargs: the other options of :func:`sim.scenarios.build_engine`
            (sensors, gains, limits, pretrain_speed, dt, substeps, plant, sink).
    """
    from .scenarios import build_engine

    return build_engine(
        controller=controller,
        speed=speed,
        pilot=pilot,
        model_error=model_error,
        accel=accel,
        leg=leg if leg is not None else "two-link",
        predictor=predictor if predictor is not None else two_link_predictor_params(),
        dmp=dmp if dmp is not None else two_link_dmp_params(),
        **kwargs,
    )


def run_two_link(engine, duration: float, progress=None) -> TwoLinkLog:
    """Run ``engine`` offline (lockstep) for ``duration`` seconds into a TwoLinkLog."""
    from .scenarios import run_trial

    return run_trial(engine, duration, progress)

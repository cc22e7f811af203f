"""Configuration of the interaction predictors (one record for every mode, so ``--set predictor.X`` reaches all)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import Validated, choice, param

__all__ = ["PredictorParams", "PREDICTOR_MODES"]

PREDICTOR_MODES = ("ilc", "paper", "robust")


@dataclass(frozen=True)
class PredictorParams(Validated):
    """Configuration of the interaction predictor."""

    mode: str = choice("ilc", PREDICTOR_MODES, doc="ilc: anticipating DMP; paper: Sec. 2.1 as printed; robust: pilot now + learned lead on a continuous phase (backend/control/robust.py)")
    nominal_amplitude: float = param(math.pi / 6, lo=0.0, hi=1.5, unit="rad", doc="pre-training cycle: amplitude")
    nominal_period: float = param(1.0, lo=0.2, hi=5.0, unit="s", doc="pre-training cycle: period (and the first tau)")
    pretrain_passes: int = param(2, lo=0, hi=20, doc="LWR passes over the nominal cycle before the trial")
    learn_passes: int = param(1, lo=1, hi=20, doc="LWR passes per gait cycle (Alg. 1 repeat)")
    learn_eps: float = param(0.0, lo=0.0, hi=100.0, doc="stop repeating when the RMS residual of f is below this (Alg. 1, line 8)")
    grid: int = param(256, lo=32, hi=4096, doc="phase samples per cycle used for learning")
    n_harmonics: int = param(10, lo=1, hi=100, doc="ilc: harmonics kept in the learned target")
    k_c_hat: float = param(100.0, lo=0.0, hi=1e5, lo_open=True, unit="N·m/rad", doc="ilc: coupling stiffness estimate (eq. 13)")
    k_b_hat: float = param(10.0, lo=0.0, hi=1e4, unit="N·m·s/rad", doc="ilc: coupling damping estimate (eq. 13)")
    error_source: str = choice("torque", ("torque", "angle"), doc="ilc: pilot error from tau_h (force sensor) or from theta_h (inclinometers)")
    gate: bool = param(True, doc="ilc: gate the predictor's authority at pattern switches")
    gate_pos_floor: float = param(2e-4, lo=0.0, hi=1.0, unit="rad", doc="gate: smallest position tolerance")
    gate_vel_floor: float = param(4e-3, lo=0.0, hi=10.0, unit="rad/s", doc="gate: smallest velocity tolerance")
    gate_pos_max: float = param(0.02, lo=0.0, hi=1.0, unit="rad", doc="gate: largest position tolerance")
    gate_vel_max: float = param(0.2, lo=0.0, hi=10.0, unit="rad/s", doc="gate: largest velocity tolerance")
    gate_noise_k: float = param(6.0, lo=0.0, hi=100.0, doc="gate: tolerance = this many RMS residuals of the pilot about its own pattern")
    gate_change_k: float = param(0.0, lo=0.0, hi=10.0, doc="gate: plus this fraction of the largest cycle-to-cycle pattern change")
    gate_pred_k: float = param(4.0, lo=1.0, hi=100.0, doc="gate: prediction-vs-pilot tolerance as a multiple of the pilot-vs-pattern one")
    gate_pred_vel: float = param(0.15, lo=0.0, hi=10.0, unit="rad/s", doc="gate: extra velocity tolerance of the prediction (DMP fit error)")
    gate_recover: float = param(0.05, lo=0.0, hi=2.0, unit="s", doc="gate: time to recover full authority")
    switch_period_change: float = param(0.03, lo=0.0, hi=1.0, doc="ilc: a gated cycle whose period changed by more than this fraction is a pattern switch (not learned from)")
    swing_only: bool = param(False, doc="predictor torque in swing only (stance from the plantar sensor), as the paper's MIP")
    changeover: float = param(0.25, lo=0.0, hi=1.0, doc="blend newly learned weights in over this fraction of a gait cycle")
    min_period: float = param(0.2, lo=0.05, hi=10.0, unit="s", doc="shortest gait period accepted from the plantar sensor")
    max_period: float = param(5.0, lo=0.1, hi=20.0, unit="s", doc="longest gait period accepted")
    phase_k: float = param(0.3, lo=0.0, hi=1.0, lo_open=True, doc="robust: fraction of a heel strike's phase error corrected (backend/control/phase.py)")
    freq_k: float = param(0.3, lo=0.0, hi=1.0, doc="robust: fraction of a heel strike's frequency error corrected")
    phase_slew: float = param(0.03, lo=0.0, hi=0.5, unit="s", doc="robust: phase corrections are slewed in over this time")
    learn_scale: float = param(0.5, lo=0.0, hi=1.0, doc="robust: learning gain = this x Gains.learn_gain (0.5: half the dead-beat gain)")
    coherence_rate: float = param(0.5, lo=0.0, hi=1.0, lo_open=True, doc="robust: weight of the newest cycle in the per-harmonic repeatability rho_k")
    q_cutoff_hz: float = param(8.0, lo=0.1, hi=500.0, unit="Hz", doc="robust: Q-filter, learn only harmonics of the cycle up to this frequency (and n_harmonics)")
    now_gain: float = param(1.0, lo=0.0, hi=1.0, doc="robust: weight g of the pilot's lead now, e_hat, in the prediction (1: all of it)")
    now_gain_schedule: bool = param(False, doc="robust: scale g by the gait-locked fraction of the measured tau_h power (broadband noise lowers it; off: it also drops once learning has removed the gait-locked part)")
    lead_gate_k: float = param(3.0, lo=0.0, hi=100.0, doc="robust: gate the lead when |e_hat| exceeds this many times the last cycle's largest error ...")
    lead_gate_floor: float = param(1e-5, lo=0.0, hi=1.0, unit="rad", doc="robust: ... plus this floor")

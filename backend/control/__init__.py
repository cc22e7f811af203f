"""Controllers of the paper: rhythmic DMP + LWR, the interaction predictor, SAC and MIP."""

from .dmp import DmpParams, Oscillator, RhythmicDmp, lwr_update, periodic_basis
from .mip import CONTROLLER_MODES, MipController
from .predictor import PREDICTOR_MODES, DmpPredictor, PredictorParams, make_predictor, predictor_for
from .sac import ACCEL_MODES, AccelEstimator, AccelParams, LegModel

__all__ = [
    "ACCEL_MODES",
    "AccelEstimator",
    "AccelParams",
    "CONTROLLER_MODES",
    "DmpParams",
    "DmpPredictor",
    "LegModel",
    "MipController",
    "Oscillator",
    "PREDICTOR_MODES",
    "PredictorParams",
    "RhythmicDmp",
    "lwr_update",
    "make_predictor",
    "periodic_basis",
    "predictor_for",
]

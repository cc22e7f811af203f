"""mipexo backend: the controller and what runs it.  No UI, no simulator imports."""

from .engine import Controller, Engine, Predictor
from .gains import GainChange, Gains, GainStore
from .params import ParameterError
from .plant import Plant, PlantFault, create_plant
from .safety import Safety, SafetyLimits
from .types import SAMPLE_FIELDS, Command, PlantState, Prediction

__all__ = [
    "Command",
    "Controller",
    "Engine",
    "GainChange",
    "GainStore",
    "Gains",
    "ParameterError",
    "Plant",
    "PlantFault",
    "PlantState",
    "Prediction",
    "Predictor",
    "SAMPLE_FIELDS",
    "Safety",
    "SafetyLimits",
    "create_plant",
]

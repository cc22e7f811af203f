"""Request models of the API, built from the same ``param(...)`` metadata as the backend's dataclasses."""

from __future__ import annotations

import sys
from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, StrictBool, create_model, field_validator
from pydantic_core import PydanticCustomError

from backend.gains import Gains
from backend.params import ParameterError, allowed_text, check_value, spec
from console.live.knobs import PILOTS, PREDICTORS
from console.live.runtime import SimKnobs
from sim.legs import LEG_NAMES

__all__ = ["model_from_params", "GainsUpdate", "SimUpdate", "TrialStart", "ControllerSet", "RecordSet", "MarkIn", "EstopIn"]

# -- models from the parameter metadata ---------------------------------------------
def _not_subnormal(owner: str, name: str, md: dict, v):
    """A subnormal float (0 < |v| < 2.2e-308) is refused: no gain means that, and it slows the arithmetic."""
    if isinstance(v, float) and v != 0.0 and abs(v) < sys.float_info.min:
        raise ParameterError(f"{owner}.{name}", v, allowed_text(md) + " (0 or a normal float; subnormals are refused)")
    return v


def _schema_extra(md: dict) -> dict:
    extra: dict[str, Any] = {}
    if md.get("lo") is not None:
        extra["exclusiveMinimum" if md.get("lo_open") else "minimum"] = md["lo"]
    if md.get("hi") is not None:
        extra["exclusiveMaximum" if md.get("hi_open") else "maximum"] = md["hi"]
    if md.get("unit"):
        extra["x-unit"] = md["unit"]
    lo, hi = md.get("lo"), md.get("hi")
    if (lo is None or lo < sys.float_info.min) and (hi is None or hi > -sys.float_info.min):
        tiny = sys.float_info.min  # the range reaches the subnormals around 0: say they are refused
        extra["allOf"] = [{"anyOf": [{"type": "null"}, {"const": 0}, {"type": "number", "minimum": tiny}, {"type": "number", "maximum": -tiny}]}]
    return extra


def model_from_params(cls, name: str, *, live_only: bool = True) -> type[BaseModel]:
    """A pydantic model whose optional fields are ``cls``'s parameters (partial update).

    Each value is checked with the backend's own ``check_value``; a violation is
    a ``param_range`` error naming the field and the allowed range.
    """
    owner = cls.__name__
    fields: dict[str, Any] = {}
    metas: dict[str, dict] = {}
    for n, md in spec(cls):
        if live_only and not md.get("live"):
            continue
        metas[n] = md
        doc = md.get("doc", "") + (f" [{md['unit']}]" if md.get("unit") else "") + f"; {allowed_text(md)}"
        fields[n] = (Optional[float], Field(None, description=doc, json_schema_extra=_schema_extra(md)))

    def _check(v, info):
        if v is None:
            return v
        md = metas[info.field_name]
        try:
            return _not_subnormal(owner, info.field_name, md, check_value(owner, info.field_name, md, v))
        except ParameterError as exc:
            raise PydanticCustomError(
                "param_range",
                "{field} = {value} is not allowed: must be {allowed}",
                {"field": exc.field, "value": exc.value, "allowed": exc.allowed},
            ) from None

    validators = {"check_range": field_validator(*metas, mode="before")(_check)}
    return create_model(name, __config__=ConfigDict(extra="forbid"), __validators__=validators, **fields)


GainsUpdate = model_from_params(Gains, "GainsUpdate")


def _sim_model():
    return model_from_params(SimKnobs, "SimUpdate")


SimUpdate = _sim_model()


_PILOT_FITS_LEG = {
    "allOf": [
        {
            "if": {"properties": {"pilot": {"enum": list(PILOTS)}}, "required": ["pilot"]},
            "then": {"properties": {"leg": {"enum": ["1dof", None]}}},
        },
        {
            "if": {"properties": {"pilot": {"enum": ["gait"]}}, "required": ["pilot"]},
            "then": {"properties": {"leg": {"enum": [*(n for n in LEG_NAMES if n != "1dof"), None]}}},
        },
        {  # the robust predictor is written for one joint (the walking legs: ilc or paper)
            "if": {"properties": {"predictor": {"enum": ["robust"]}}, "required": ["predictor"]},
            "then": {"properties": {"leg": {"enum": ["1dof", None]}}},
        },
    ]
}
"""The pilot and the predictor fit the leg: the registry's pilots and the robust predictor are the 1-DOF leg's, gait the walking legs' (422 otherwise)."""


class TrialStart(BaseModel):
    """Start a trial.  Omitted fields keep the console's current choice.

    A pilot that does not fit the leg is a 422; one that does not fit the
    console's own leg or plant (``mipexo serve --leg``, ``--plant``) is a 409.
    """

    model_config = ConfigDict(extra="forbid", json_schema_extra=_PILOT_FITS_LEG)
    controller: Optional[Literal["mip", "sac"]] = Field(None, description="MIP or SAC")
    plant: Optional[str] = Field(None, min_length=1, max_length=40, description="plant registry name; must be the console's plant (e.g. 'sim')")
    pilot: Optional[Literal[PILOTS + ("gait",)]] = Field(None, description="pilot trajectory (simulated plant): " + ", ".join(PILOTS) + " for the 1-DOF leg (`file`: the console's `--pilot-file`), gait (the default) for the walking legs")  # type: ignore[valid-type]
    predictor: Optional[Literal[PREDICTORS]] = Field(None, description="interaction predictor: robust (the 1-DOF default), ilc (the walking legs' default) or paper (as printed)")  # type: ignore[valid-type]
    leg: Optional[Literal[LEG_NAMES]] = Field(None, description="which leg of the registry: " + ", ".join(LEG_NAMES) + " (default: the console's, `mipexo serve --leg`)")  # type: ignore[valid-type]
    duration: Optional[float] = Field(None, gt=0, le=86400.0, description="expected length of the trial [s], at most a day (default: the console's, 120 s): a recorded trial is refused (409) when the recordings disk cannot hold that much")
    warm_start: Optional[str] = Field(None, min_length=1, max_length=128, description="start the robust predictor from a learned state: a catalogue trial id, or `offer` (the one `GET /api/trials/warm-start` offers); a state of another subject, leg, pilot or preset is refused (409, the detail naming the field as a 422 does, e.g. `warm_start.meta.pilot.amplitude`); omitted: cold start")
    speed: Optional[float] = Field(None, description="two-link leg: walking speed of the gait pilot [m/s] (sets the simulation knob `speed`); " + allowed_text(dict(spec(SimKnobs))["speed"]), json_schema_extra=_schema_extra(dict(spec(SimKnobs))["speed"]))

    @field_validator("speed", mode="before")
    @classmethod
    def _check_speed(cls, v):
        if v is None:
            return v
        try:
            md = dict(spec(SimKnobs))["speed"]
            return _not_subnormal("SimKnobs", "speed", md, check_value("SimKnobs", "speed", md, v))
        except ParameterError as exc:
            raise PydanticCustomError(
                "param_range", "{field} = {value} is not allowed: must be {allowed}", {"field": exc.field, "value": exc.value, "allowed": exc.allowed}
            ) from None


class ControllerSet(BaseModel):
    model_config = ConfigDict(extra="forbid")
    controller: Literal["mip", "sac"]


class RecordSet(BaseModel):
    model_config = ConfigDict(extra="forbid")
    on: StrictBool = Field(description="true or false (not 0/1, not a string)")


class MarkIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    note: str = Field("mark", max_length=500)


class EstopIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: str = Field("", max_length=200)



"""The simulated legs of ``serve --preset`` for offline trials: leg, sensors and the eq. 7 acceleration source.

``paper`` (default of ``simulate``): the paper's light aluminium bar, ideal sensors,
the unfiltered one-step-old acceleration (Table 1 as measured so far).
``rig_like`` (default of ``serve``): the human-scale leg of :mod:`sim.rig_like` with
its sensor effects, and the 50 Hz low-pass on the measured acceleration the live
engine applies (``console.engine_proc.ACCEL_CUTOFF_HZ``; a rig filters it).
"""

from __future__ import annotations

from backend.control import AccelParams
from backend.params import ParameterError

from .leg import LegParams
from .plant import SensorParams
from .rig_like import PRESETS, preset

__all__ = ["TRIAL_PRESETS", "RIG_LIKE_ACCEL_CUTOFF_HZ", "trial_preset"]

RIG_LIKE_ACCEL_CUTOFF_HZ = 50.0
"""As the live engine (console.engine_proc.ACCEL_CUTOFF_HZ)."""

TRIAL_PRESETS = tuple(PRESETS)


def trial_preset(name: str, source: str = "measured") -> tuple[LegParams, SensorParams, AccelParams]:
    """(leg, sensors, accel) of preset ``name`` (``paper`` or ``rig_like``); unknown names raise ParameterError."""
    leg, sensors = preset(name)
    cutoff = RIG_LIKE_ACCEL_CUTOFF_HZ if (name == "rig_like" and source == "measured") else 0.0
    return leg, sensors, AccelParams(source=source, cutoff_hz=cutoff)


def trial_setup(*, preset_name: str, pilot: str, pilot_file: str | None, items: list[str], duration: float, accel_source: str, base: dict) -> dict:
    """``simulate``'s options -> build_engine keyword arguments (leg, sensors, accel, pilot, ...).

    ``--set pilot.FIELD=VALUE`` items build the pilot; the other items override
    the preset's leg/sensors/accel and ``base`` (parse_overrides).  A run longer
    than a pilot file is refused with ParameterError.
    """
    from .pilots import make_pilot, pilot_from_settings, split_pilot_settings
    from .scenarios import parse_overrides

    leg, sensors, accel = trial_preset(preset_name, accel_source)
    pilot_items, rest = split_pilot_settings(items)
    if pilot_file:
        if pilot_items:
            raise ParameterError("--set pilot.*", sorted(pilot_items), "not used with --pilot-file (the file is the pilot)")
        pilot_obj = make_pilot("file", path=pilot_file)
        if duration > pilot_obj.duration() + 1e-9:
            raise ParameterError("--duration", duration, f"at most {pilot_obj.duration():g} s, the length of {pilot_file}")
    else:
        pilot_obj = pilot_from_settings(pilot, pilot_items)
    o = parse_overrides(rest, {**base, "leg": leg, "sensors": sensors, "accel": accel})
    return {"pilot": pilot_obj, **o}

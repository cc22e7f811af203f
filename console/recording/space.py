"""Free space for a recording: refuse a recorded trial that the recordings disk cannot hold.

The figures are measured (``mipexo bench --soak`` prints the bytes per second of
its recording): one .rrd of a 1 kHz trial takes about ``BYTES_PER_TICK[leg]``
bytes per tick plus ``STATIC_BYTES`` once (blueprint, trial description).
"""

from __future__ import annotations

import os
import shutil

from console.live.events import Conflict

__all__ = ["BYTES_PER_TICK", "STATIC_BYTES", "MARGIN", "recording_bytes", "check_free_space"]

BYTES_PER_TICK = {"1dof": 230.0, "two-link": 460.0}
"""Bytes of .rrd per control tick (measured at 1 kHz, rounded up)."""
STATIC_BYTES = 100_000
"""Blueprint, trial description, closing summary (bytes)."""
MARGIN = 1.25
"""Head-room factor over the estimate (events, gain changes, the file system's own blocks)."""


def recording_bytes(*, leg: str, rate: float, duration: float) -> int:
    """Bytes a recording of ``duration`` seconds at ``rate`` Hz on ``leg`` needs (with :data:`MARGIN`)."""
    per_tick = BYTES_PER_TICK.get(leg, max(BYTES_PER_TICK.values()))
    return int(MARGIN * (STATIC_BYTES + per_tick * rate * duration))


def check_free_space(directory: str | os.PathLike, *, leg: str, rate: float, duration: float) -> int:
    """Raise Conflict when ``directory``'s disk has less free space than the recording needs.

    Args:
        directory: the recordings directory (created if missing).
        leg: "1dof" or "two-link".
        rate: control rate (Hz).
        duration: the trial's expected length (s), > 0.

    Returns:
        the free bytes.
    """
    from backend.params import ParameterError

    if not (isinstance(duration, (int, float)) and duration > 0 and duration == duration):
        raise ParameterError("duration", duration, "> 0 s (the trial's expected length)")
    os.makedirs(directory, exist_ok=True)
    free = shutil.disk_usage(directory).free
    need = recording_bytes(leg=leg, rate=rate, duration=duration)
    if free < need:
        raise Conflict(
            f"not enough free space for the recording: {free / 1e6:.2f} MB free in {os.fspath(directory)!r}, "
            f"a {duration:g} s {leg} trial at {rate:g} Hz needs about {need / 1e6:.2f} MB; "
            "free some space, give a shorter duration, or switch recording off"
        )
    return free

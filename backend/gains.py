"""Live gains: one validated, immutable value, swapped atomically in a store.

The engine reads ``store.current`` once per tick (one reference read) and
slews its working copy toward it, so a slider never causes a torque step.
Every change is kept as a :class:`GainChange` (who, when, old -> new).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from .params import ParameterError, Validated, param, spec

__all__ = ["Gains", "GainChange", "GainStore", "ParameterError"]


@dataclass(frozen=True)
class Gains(Validated):
    """Controller gains an operator may change during a trial."""

    k_s: float = param(100.0, lo=0.0, hi=2000.0, unit="N·m/rad", doc="impedance stiffness k_s, eq. 6", live=True)
    k_d: float = param(10.0, lo=0.0, hi=200.0, unit="N·m·s/rad", doc="impedance damping k_d, eq. 6", live=True)
    alpha: float = param(100.0, lo=1.0, hi=1000.0, lo_open=True, doc="sensitivity factor alpha, eq. 7", live=True)
    lam: float = param(0.995, lo=0.5, hi=1.0, lo_open=True, doc="LWR forgetting factor lambda, Alg. 1", live=True)
    learn_gain: float = param(2.0, lo=0.0, hi=4.0, doc="learning gain L of the anticipating predictor", live=True)

    def blend(self, target: "Gains", s: float) -> "Gains":
        """(1 - s) * self + s * target, for 0 <= s <= 1, without re-validation.

        The allowed ranges are intervals, so a convex combination of two valid
        values is valid; skipping the checks keeps the per-tick slew cheap.
        """
        g = object.__new__(Gains)
        for f in _FIELDS:
            a = getattr(self, f)
            object.__setattr__(g, f, a + s * (getattr(target, f) - a))
        return g


_FIELDS = tuple(f.name for f in dataclasses.fields(Gains))


@dataclass(frozen=True, slots=True)
class GainChange:
    """One accepted change of one gain."""

    time: float
    """Wall-clock time of the change (s since the epoch)."""
    source: str
    """Who changed it: "api", "slider", "cli", ..."""
    name: str
    old: float
    new: float


class GainStore:
    """Thread-safe holder of the current :class:`Gains` (or of any other Validated record).

    Readers take ``store.current`` without locking (an atomic reference read);
    writers go through :meth:`update`, which validates the whole new value
    before publishing it.  Listeners are called (in the writer's thread) with
    the list of changes.
    """

    def __init__(self, gains: Validated | None = None) -> None:
        self._current = gains if gains is not None else Gains()
        self._lock = threading.Lock()
        self._listeners: list[Callable[[list[GainChange]], None]] = []
        self.history: list[GainChange] = []

    @property
    def current(self) -> Gains:
        return self._current

    def subscribe(self, fn: Callable[[list[GainChange]], None]) -> None:
        self._listeners.append(fn)

    def update(self, source: str, **changes: Any) -> list[GainChange]:
        """Validate and apply ``changes``; raise ParameterError (nothing applied) on a bad value."""
        with self._lock:
            old = self._current
            new = old.replace(**changes)
            now = time.time()
            log = [
                GainChange(now, source, k, getattr(old, k), getattr(new, k))
                for k, _ in spec(new)
                if getattr(old, k) != getattr(new, k)
            ]
            self._current = new
            self.history.extend(log)
        for fn in self._listeners:
            fn(log)
        return log

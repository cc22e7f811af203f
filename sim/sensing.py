"""Gait-event sensing: what a plantar (heel-strike) sensor reports of the pilot's cycle starts.

A real heel-strike switch reports late and unevenly, sometimes not at all and
sometimes twice.  :class:`GaitEventSensor` turns the pilot's true cycle starts
(its phase crossing a multiple of 2 pi, located between ticks by linear
interpolation of the phase) into reported events:

* ``event_delay`` (s): every report comes this much late;
* ``event_jitter`` (s): plus a uniform random delay in [0, event_jitter] -- a
  sensor cannot report before the foot lands, so the jitter is late-only;
* ``event_miss``: the probability that a heel strike is not reported;
* ``event_spurious``: the probability, per true heel strike, of one extra
  (false) report at a uniform random time 15-85 % of a cycle later.

A report becomes the plant's ``gait_event`` on the first tick at or after its
time (several reports within one tick are one event).  The random draws are
made per *true* heel strike, four each, from a generator seeded by
``sensors.seed``: they depend on the pilot only, never on the controller, so
SAC and MIP in one comparison see exactly the same events.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

__all__ = ["GaitEventSensor"]

TWO_PI = 2.0 * math.pi

_SPURIOUS_WINDOW = (0.15, 0.85)
"""Where in the following cycle a false report falls (fraction of the last period)."""


class GaitEventSensor:
    """Reported heel strikes of one simulated trial.

    Args:
        event_delay: constant reporting delay (s).
        event_jitter: upper end of the uniform late-only extra delay (s).
        event_miss: probability that a heel strike goes unreported.
        event_spurious: probability per heel strike of one false report.
        seed: seeds the generator (together with a fixed stream tag, so the
            event draws never share a stream with the sensor noise).
    """

    def __init__(
        self,
        *,
        event_delay: float = 0.0,
        event_jitter: float = 0.0,
        event_miss: float = 0.0,
        event_spurious: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.event_delay = float(event_delay)
        self.event_jitter = float(event_jitter)
        self.event_miss = float(event_miss)
        self.event_spurious = float(event_spurious)
        self.seed = int(seed)
        self.reset(0.0, 0.0)

    @classmethod
    def from_sensors(cls, sensors) -> "GaitEventSensor":
        """The sensor described by a :class:`sim.plant.SensorParams`."""
        return cls(
            event_delay=sensors.event_delay,
            event_jitter=sensors.event_jitter,
            event_miss=sensors.event_miss,
            event_spurious=sensors.event_spurious,
            seed=sensors.seed,
        )

    @property
    def ideal(self) -> bool:
        return not (self.event_delay or self.event_jitter or self.event_miss or self.event_spurious)

    def reset(self, t0: float, phase0: float) -> None:
        """Start a trial at time ``t0`` with the pilot at unwrapped phase ``phase0``."""
        self._rng = np.random.default_rng([self.seed, 0x6A17])
        self._t_prev, self._phase_prev = float(t0), float(phase0)
        self._cycle = math.floor(phase0 / TWO_PI + 1e-9)
        self._pending: list[float] = []
        self._last_true: float | None = None
        self._period = 1.0
        self.true_events: list[float] = []
        """Times (s) of the pilot's true heel strikes, sub-tick."""
        self.reported: list[float] = []
        """Ticks (s) on which an event was reported."""
        if abs(phase0 - TWO_PI * round(phase0 / TWO_PI)) < 1e-9:  # the trial starts on a heel strike
            self._strike(float(t0))

    def _strike(self, t_true: float) -> None:
        if self._last_true is not None and t_true > self._last_true:
            self._period = t_true - self._last_true
        self._last_true = t_true
        self.true_events.append(t_true)
        u_miss, u_jit, u_spur, u_where = self._rng.random(4)  # always four draws: same stream whatever is enabled
        if u_miss >= self.event_miss:
            bisect.insort(self._pending, t_true + self.event_delay + u_jit * self.event_jitter)
        if u_spur < self.event_spurious:
            lo, hi = _SPURIOUS_WINDOW
            bisect.insort(self._pending, t_true + (lo + (hi - lo) * u_where) * self._period)

    def update(self, t: float, phase: float) -> int:
        """The pilot is at unwrapped ``phase`` at tick time ``t``: 1 if an event is reported on this tick."""
        cycle = math.floor(phase / TWO_PI + 1e-9)
        if cycle > self._cycle:
            t0, p0 = self._t_prev, self._phase_prev
            for n in range(self._cycle + 1, cycle + 1):
                target = n * TWO_PI
                frac = (target - p0) / (phase - p0) if phase > p0 else 1.0
                self._strike(t0 + min(1.0, max(0.0, frac)) * (t - t0))
            self._cycle = cycle
        self._t_prev, self._phase_prev = t, phase
        pend = self._pending
        if pend and pend[0] <= t + 1e-12:
            while pend and pend[0] <= t + 1e-12:
                pend.pop(0)
            self.reported.append(t)
            return 1
        return 0

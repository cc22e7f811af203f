"""A continuous gait-phase estimate with heel strikes only as corrections (shareable by joints, eq. 12).

The phase of a time fraction of the last cycle inherits every error of the
heel-strike sensor: a report 5 ms late shifts the whole next cycle by 5 ms.
:class:`PhaseEstimator` instead integrates its own frequency,

    phi(t + dt) = phi(t) + omega_hat dt + (correction slewed in),

so the phase is continuous and defined between ticks (sub-tick: it is a real
number, not a tick count), and treats each reported heel strike as a noisy
measurement of "phi = 0 (mod 2 pi) now":

    err = -wrap(phi_at_report)                       (in (-pi, pi])
    phi   += k_phase err        (slewed in over ``slew`` s, no step)
    omega += k_freq (2 pi n / dT - omega)            (dT since the last accepted report, n cycles)

a second-order phase-locked loop.  With k_phase < 1 a late-only jitter of
width j moves the phase by k_phase j / 2 on average per report and by much less
than j in the spread; a constant delay is a constant phase offset, which the
learning (sim the predictor) absorbs.

Reports are screened, so that one missed or false event does not reset it:

* the first report sets phi = 0; the second measures omega directly;
* a report less than ``min_gap`` of a cycle after the last accepted one is
  false (a double trigger) and ignored;
* a report whose |err| exceeds ``reject`` is an outlier and ignored, unless
  ``relock_after`` outliers come in a row (the gait really changed): then the
  estimator re-locks (phi = 0, omega from the last interval);
* a gap of n ~ dT / T_hat cycles (n >= 2) means n - 1 missed reports: the
  frequency update uses dT / n;
* two consecutive intervals between raw reports that agree with each other
  (within ``relock_match``) but not with T_hat (by more than ``relock_change``)
  are a new gait period: the estimator re-locks to it at once (a frequency step).

One estimator serves any number of joints: it knows nothing of angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import Validated, param

__all__ = ["PhaseParams", "PhaseEstimator"]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class PhaseParams(Validated):
    """Gains and screens of the continuous phase estimate."""

    period0: float = param(1.0, lo=0.2, hi=5.0, unit="s", doc="gait period assumed before two heel strikes have been seen")
    k_phase: float = param(0.3, lo=0.0, hi=1.0, lo_open=True, doc="fraction of a heel strike's phase error corrected")
    k_freq: float = param(0.3, lo=0.0, hi=1.0, doc="fraction of the measured frequency error corrected per heel strike")
    slew: float = param(0.03, lo=0.0, hi=0.5, unit="s", doc="a phase correction is slewed in over about this time")
    reject: float = param(1.2, lo=0.05, hi=math.pi, unit="rad", doc="a report with |phase error| above this is an outlier")
    relock_after: int = param(2, lo=1, hi=10, doc="re-lock after this many outliers in a row")
    min_gap: float = param(0.5, lo=0.0, hi=0.95, doc="a report within this fraction of a cycle of the last one is false")
    relock_match: float = param(0.08, lo=0.0, hi=0.5, doc="two raw intervals within this fraction of each other ...")
    relock_change: float = param(0.2, lo=0.0, hi=2.0, doc="... and this far from the current period are a new period")
    min_period: float = param(0.2, lo=0.05, hi=10.0, unit="s", doc="shortest believable gait period")
    max_period: float = param(5.0, lo=0.1, hi=20.0, unit="s", doc="longest believable gait period")


class PhaseEstimator:
    """Continuous phase phi (unwrapped, rad) and frequency omega (rad/s); see the module docstring.

    ``step`` is scalar ``math`` only (a few hundred ns).  ``cycle`` counts the
    completed cycles of the estimate (floor(phi / 2 pi), never decreasing);
    ``step`` returns True on the tick it increases (the learning boundary).
    ``irregular`` counts reports that were screened out or moved the estimate by
    a re-lock; ``confident`` is False from such a report until a regular one.
    """

    def __init__(self, params: PhaseParams | None = None) -> None:
        self.params = params if params is not None else PhaseParams()
        self.reset()

    def reset(self, *, omega: float | None = None) -> None:
        p = self.params
        self.phi = 0.0
        self.omega = TWO_PI / p.period0 if omega is None else float(omega)
        self.cycle = 0
        self.t = 0.0
        self._pending = 0.0
        self._t_last: float | None = None
        self._reports = 0
        self._outliers = 0
        self.accepted = 0
        self.rejected = 0
        self.last_error = 0.0
        self.relocks = 0
        self.irregular = 0
        self.confident = False
        self._raw: list[float] = []

    @property
    def wrapped(self) -> float:
        """phi in [0, 2 pi)."""
        return self.phi % TWO_PI

    def to_state(self) -> dict:
        return {"omega": self.omega}

    def step(self, t: float, dt: float, event: bool) -> bool:
        """Advance to time ``t`` (one tick of ``dt``); ``event``: a heel strike was reported on this tick."""
        self.t = t
        phi = self.phi + self.omega * dt
        pend = self._pending
        if pend != 0.0:
            slew = self.params.slew
            part = pend if slew <= dt else pend * (dt / slew)
            phi += part
            self._pending = pend - part
        self.phi = phi
        if event:
            self._report(t)
        c = math.floor(self.phi / TWO_PI)
        if c > self.cycle:
            self.cycle = c
            return True
        return False

    def _report(self, t: float) -> None:
        p = self.params
        self._reports += 1
        err = -(((self.phi + math.pi) % TWO_PI) - math.pi)
        self.last_error = err
        if self._t_last is None:  # first heel strike: this is phase 0
            self._relock(t, None)
            return
        gap = t - self._t_last
        T = TWO_PI / self.omega
        raw = self._raw
        raw.append(t)
        if len(raw) > 3:
            del raw[0]
        if len(raw) == 3 and self.accepted >= 2:
            g1, g2 = raw[2] - raw[1], raw[1] - raw[0]
            if abs(g1 - g2) < p.relock_match * g1 and abs(g1 - T) > p.relock_change * T and p.min_period <= g1 <= p.max_period:
                self.relocks += 1
                self._relock(t, TWO_PI / g1)
                return
        if self.accepted < 2:  # second heel strike: measure the period directly
            if p.min_period <= gap <= p.max_period:
                self._relock(t, TWO_PI / gap)
            else:
                self._relock(t, None)
            return
        if gap < p.min_gap * T:  # a double trigger
            self.rejected += 1
            self._doubt()
            return
        n = max(1, round(gap / T))
        if abs(err) > p.reject:
            self.rejected += 1
            self._doubt()
            self._outliers += 1
            if self._outliers >= p.relock_after:
                w = TWO_PI * n / gap if p.min_period <= gap / n <= p.max_period else None
                self._relock(t, w)
            return
        self._outliers = 0
        self.accepted += 1
        if n >= 2:  # missed reports, or the gait slowed by half: undecided until the next one
            self._doubt()
        else:
            self.confident = True
        self._pending += p.k_phase * err
        w_meas = TWO_PI * n / gap
        if p.min_period <= TWO_PI / w_meas <= p.max_period:
            self.omega += p.k_freq * (w_meas - self.omega)
        self._t_last = t

    def _doubt(self) -> None:
        """An irregular report: the phase is not to be trusted until a regular one comes."""
        self.irregular += 1
        self.confident = False

    def _relock(self, t: float, omega: float | None) -> None:
        """phi := 0 (mod 2 pi) now, at the next whole cycle so the cycle count never goes back."""
        base = TWO_PI * math.floor(self.phi / TWO_PI + 0.5)
        moved = abs(self.phi - base) > 0.1 or (omega is not None and abs(omega - self.omega) > 0.05 * self.omega)
        if moved:
            self._doubt()
        else:
            self.confident = True
        self.phi = max(base, TWO_PI * self.cycle)
        self._pending = 0.0
        if omega is not None:
            self.omega = float(omega)
        self._t_last = t
        self._outliers = 0
        self.accepted += 1

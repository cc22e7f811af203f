"""The real-time clock of the live engine: absolute deadlines, overrun counting, period statistics.

The clock keeps absolute deadlines (``next += period``), never ``sleep(period)``,
so a late tick does not shift every later one.  When a tick runs past more than
one whole period the clock *skips* the missed deadlines (counting them) instead
of bursting through them back to back: a burst would feed the plant a run of
ticks at the wrong time.

Period error is the lateness of each wake-up against its deadline (s, >= 0 in
practice).  It is accumulated in a fixed histogram (1 µs bins), so percentiles
over a whole trial cost nothing per tick and no memory grows.

Nothing here allocates per tick, logs or touches the disk.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import time
from dataclasses import dataclass

import numpy as np

__all__ = ["RealtimeClock", "PeriodStats", "try_realtime", "RealtimeReport", "RATE_MIN", "RATE_MAX"]

RATE_MIN = 200.0
"""Lowest control rate the live engine accepts (Hz)."""
RATE_MAX = 2000.0
"""Highest control rate the live engine accepts (Hz)."""

_BIN_S = 1e-6
_N_BINS = 20_000  # 0 .. 20 ms in 1 µs bins; the last bin holds everything later


@dataclass(frozen=True, slots=True)
class RealtimeReport:
    """What :func:`try_realtime` obtained from the OS."""

    policy: str
    """"SCHED_FIFO" or "SCHED_OTHER"."""
    priority: int
    """Real-time priority (0 under SCHED_OTHER)."""
    detail: str
    """Why the fallback was taken, or what else was set (timer slack, CPU)."""


def try_realtime(priority: int = 50, *, cpu: int | None = None) -> RealtimeReport:
    """Ask for SCHED_FIFO at ``priority`` for the calling process; fall back cleanly.

    Also sets the timer slack to 1 ns (Linux ``prctl``), which takes ~50 µs off
    every ``sleep``, and optionally pins the process to ``cpu``.  Never raises.
    """
    notes: list[str] = []
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        PR_SET_TIMERSLACK = 29
        if libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(1), 0, 0, 0) == 0:
            notes.append("timer slack 1 ns")
    except (OSError, AttributeError):
        pass
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {cpu})
            notes.append(f"pinned to CPU {cpu}")
        except OSError as exc:
            notes.append(f"no CPU pinning ({exc.strerror})")
    if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO"):
        try:
            lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
            prio = max(lo, min(hi, int(priority)))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            return RealtimeReport("SCHED_FIFO", prio, ", ".join(notes))
        except OSError as exc:
            notes.insert(0, f"SCHED_FIFO refused ({exc.strerror or exc})")
    else:
        notes.insert(0, "SCHED_FIFO not available on this OS")
    return RealtimeReport("SCHED_OTHER", 0, ", ".join(notes))


class PeriodStats:
    """Histogram of wake-up lateness (1 µs bins up to 20 ms) with counts and a maximum."""

    def __init__(self) -> None:
        self.hist = np.zeros(_N_BINS, dtype=np.int64)
        self.count = 0
        self.max_s = 0.0
        self.sum_s = 0.0

    def reset(self) -> None:
        self.hist[:] = 0
        self.count = 0
        self.max_s = 0.0
        self.sum_s = 0.0

    def add(self, err_s: float) -> None:
        i = int(err_s * 1e6)
        if i < 0:
            i = 0
        elif i >= _N_BINS:
            i = _N_BINS - 1
        self.hist[i] += 1
        self.count += 1
        self.sum_s += err_s
        if err_s > self.max_s:
            self.max_s = err_s

    def percentile(self, q: float) -> float:
        """The q-th percentile (0..100) of the lateness (s), from the histogram (upper bin edge)."""
        return percentile_from_hist(self.hist, q)

    def summary(self) -> dict[str, float]:
        return {
            "count": self.count,
            "p50_s": self.percentile(50),
            "p99_s": self.percentile(99),
            "p999_s": self.percentile(99.9),
            "max_s": self.max_s,
            "mean_s": self.sum_s / self.count if self.count else 0.0,
        }


def percentile_from_hist(hist: np.ndarray, q: float) -> float:
    """Percentile (s) of a 1 µs-bin histogram as produced by :class:`PeriodStats`."""
    n = int(hist.sum())
    if n == 0:
        return math.nan
    c = np.cumsum(hist)
    k = int(np.searchsorted(c, math.ceil(q / 100.0 * n)))
    return (min(k, len(hist) - 1) + 1) * _BIN_S


class RealtimeClock:
    """Absolute-deadline periodic clock.

    Usage::

        clock = RealtimeClock(1000.0)
        clock.start()
        while running:
            clock.wait()      # sleeps to the next deadline, records lateness
            engine.tick()
            clock.done()      # counts an overrun if the tick ran past the next deadline

    Args:
        rate: ticks per second, in [RATE_MIN, RATE_MAX].
        spin: the last part of each wait (s) is spent spinning on the clock
            instead of sleeping; 0 sleeps all the way (cheapest on a shared CPU).

    Attributes:
        overruns: ticks whose work ended after the next deadline.
        skipped: deadlines skipped because a tick ran later than one whole period.
        ticks: completed waits.
    """

    def __init__(self, rate: float = 1000.0, *, spin: float = 0.0) -> None:
        if not (isinstance(rate, (int, float)) and RATE_MIN <= rate <= RATE_MAX):
            from .params import ParameterError

            raise ParameterError("rate", rate, f"in [{RATE_MIN:g}, {RATE_MAX:g}] Hz")
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.spin = float(spin)
        self.stats = PeriodStats()
        self.overruns = 0
        self.skipped = 0
        self.ticks = 0
        self.last_err = 0.0
        self._next = 0.0
        self._t0 = 0.0
        self._now = time.perf_counter

    def start(self) -> None:
        """First deadline one period from now; statistics cleared."""
        self._t0 = self._now()
        self._next = self._t0 + self.period
        self.stats.reset()
        self.overruns = self.skipped = self.ticks = 0

    def wait(self) -> float:
        """Sleep until the current deadline; return the lateness (s)."""
        now = self._now
        target = self._next
        remaining = target - now()
        if remaining > self.spin:
            time.sleep(remaining - self.spin)
        if self.spin > 0.0:
            while now() < target:
                pass
        err = now() - target
        self.last_err = err
        self.stats.add(err)
        self.ticks += 1
        return err

    def done(self) -> None:
        """End of the tick's work: advance the deadline, count an overrun and skip if late."""
        self._next += self.period
        late = self._now() - self._next
        if late > 0.0:
            self.overruns += 1
            if late > self.period:  # skip, do not burst
                k = int(late / self.period)
                self.skipped += k
                self._next += k * self.period

    @property
    def achieved_rate(self) -> float:
        """Completed ticks per second of wall time since :meth:`start`."""
        el = self._now() - self._t0
        return self.ticks / el if el > 0 else 0.0

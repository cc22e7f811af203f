"""Console heartbeat watchdog: no heartbeat for ``timeout`` seconds -> the engine goes safe.

The console sends a heartbeat every ~100 ms.  The control thread asks
:meth:`Heartbeat.expired` once per tick (two float reads, no lock); the
engine answers an expiry with ``safety.trip("heartbeat_lost")``: zero torque,
latched until an explicit reset.  A closed command pipe (the console process
died) cuts the heartbeat at once instead of waiting for the timeout.
"""

from __future__ import annotations

import time

__all__ = ["Heartbeat"]


class Heartbeat:
    """Last-seen time of the console.  ``beat``/``cut`` from any thread; ``expired`` from the control thread.

    Args:
        timeout: seconds without a heartbeat before :meth:`expired` says so.
        clock: a monotonic clock (``time.monotonic``; shared by all processes on Linux).
    """

    def __init__(self, timeout: float = 0.5, *, clock=time.monotonic) -> None:
        if not (0.01 <= timeout <= 60.0):
            from .params import ParameterError

            raise ParameterError("heartbeat_timeout", timeout, "in [0.01, 60] s")
        self.timeout = float(timeout)
        self._clock = clock
        self.last = clock()
        self.cut_reason = ""
        self._cut_at: float | None = None

    def beat(self) -> None:
        self.last = self._clock()

    def cut(self, reason: str) -> None:
        """The console is gone for good (pipe closed)."""
        if self._cut_at is None:
            self.cut_reason = reason
            self._cut_at = self._clock()

    @property
    def is_cut(self) -> bool:
        return self._cut_at is not None

    def since_cut(self, now: float | None = None) -> float:
        """Seconds since :meth:`cut` (0 if not cut)."""
        if self._cut_at is None:
            return 0.0
        return (self._clock() if now is None else now) - self._cut_at

    def age(self, now: float | None = None) -> float:
        return (self._clock() if now is None else now) - self.last

    def expired(self, now: float) -> bool:
        return self._cut_at is not None or now - self.last > self.timeout

    def reason(self, now: float | None = None) -> str:
        if self._cut_at is not None:
            return self.cut_reason
        return f"no console heartbeat for {self.age(now) * 1e3:.0f} ms (timeout {self.timeout * 1e3:.0f} ms)"

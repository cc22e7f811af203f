"""A bus reader thread that survives every exception (python-can #1667).

python-can's ``Notifier`` thread ends on the first exception from ``recv()``;
a reader that dies silently leaves a rig running on its last command.  This
one catches everything, hands it to ``on_error`` and reads on (backing off
1-50 ms while ``recv`` keeps failing).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import can

__all__ = ["BusReader"]


class BusReader:
    """One thread calling ``bus.recv`` until :meth:`stop`.

    Args:
        bus: the bus to read.
        on_message: called in the reader thread with each frame.
        on_error: called in the reader thread with ``(exception, where)``,
            ``where`` being ``"recv"`` or ``"handler"`` (an exception from
            ``on_message``).
        name: thread name.
        poll: ``recv`` timeout (s): how soon :meth:`stop` is noticed.
    """

    def __init__(
        self,
        bus: can.BusABC,
        on_message: Callable[[can.Message], None],
        on_error: Callable[[BaseException, str], None],
        *,
        name: str = "can-rx",
        poll: float = 0.05,
    ) -> None:
        self.bus = bus
        self._on_message = on_message
        self._on_error = on_error
        self._poll = poll
        self._running = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> "BusReader":
        self._running = True
        self._thread.start()
        return self

    def stop(self, timeout: float = 1.0) -> None:
        """Ask the thread to end and wait up to ``timeout`` s (call before shutting the bus down)."""
        self._running = False
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        backoff = 0.001
        while self._running:
            try:
                msg = self.bus.recv(self._poll)
            except Exception as exc:
                if not self._running:
                    break
                self._report(exc, "recv")
                time.sleep(backoff)
                backoff = min(0.05, backoff * 2)
                continue
            backoff = 0.001
            if msg is None:
                continue
            try:
                self._on_message(msg)
            except Exception as exc:
                self._report(exc, "handler")

    def _report(self, exc: BaseException, where: str) -> None:
        try:
            self._on_error(exc, where)
        except Exception:  # the error handler itself must not end the reader
            pass

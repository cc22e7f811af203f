"""CAN traffic to a python-can log file, written by its own thread.

The control thread and the bus reader only put messages on a queue (no disk
I/O on the real-time path); a writer thread drains it into ``can.Logger``,
which picks the format from the suffix: ``.blf`` (Vector BLF), ``.log``
(candump -L), ``.asc``, ``.csv``, ...
"""

from __future__ import annotations

import os
import queue
import threading
from pathlib import Path

import can

__all__ = ["CanLog"]

_STOP = object()


class CanLog:
    """One log file.  :meth:`put` is thread-safe and never blocks; :meth:`close` flushes.

    Args:
        path: the file; its suffix chooses the format (``.blf``, ``.log``, ``.asc``).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = can.Logger(str(self.path))
        # BLF numbers channels (16 bits) and python-can parses digits out of a
        # channel name ("test-1234567"); give each name a small number instead.
        self._numbered = self.path.suffix.lower() == ".blf"
        self._channels: dict[object, int] = {}
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.written = 0
        self.errors = 0
        self.last_error = ""
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"can-log:{self.path.name}", daemon=True)
        self._thread.start()

    def put(self, msg: can.Message) -> None:
        """Queue one frame (rx or tx) for the file."""
        if not self._closed:
            self._q.put(msg)

    def _run(self) -> None:
        # Disk I/O is not real-time work: started from the engine's SCHED_FIFO threads, this thread
        # would inherit their policy and compete with the control thread and the bus reader.
        if hasattr(os, "sched_setscheduler"):
            try:
                if os.sched_getscheduler(0) != os.SCHED_OTHER:
                    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        q, writer = self._q, self._writer
        while True:
            msg = q.get()
            if msg is _STOP:
                break
            try:
                if self._numbered and msg.channel is not None and not isinstance(msg.channel, int):
                    msg.channel = self._channels.setdefault(msg.channel, len(self._channels))
                writer.on_message_received(msg)
                self.written += 1
            except Exception as exc:  # a full disk must not take the bus down with it
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"

    def close(self, timeout: float = 5.0) -> int:
        """Write what is queued, close the file; returns the number of frames written.  Idempotent."""
        if not self._closed:
            self._closed = True
            self._q.put(_STOP)
            self._thread.join(timeout)
            try:
                self._writer.stop()
            except Exception as exc:
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
        return self.written

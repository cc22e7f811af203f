"""Engine supervision: the console notices a lost engine at once, says so, and can bring up a fresh one.

A part of :class:`~console.live.runtime.Runtime`.  The **watch** thread of each
engine waits on the engine process's sentinel (``multiprocessing.connection.wait``:
it wakes the moment the process exits, for any reason, SIGKILL included) and,
every ``watch_period``, checks that the engine's control thread still publishes
its status block (its own proof of life, ``mono``, every 50 ticks).  When the
process exits, or its status is older than ``stall_timeout`` (a hung engine,
which is then killed), the console latches ``engine_lost``:

* ``fault`` is ``"engine_lost"`` (``fault_detail`` says why) and a ``fault``
  event goes to every subscriber (WebSocket, view banner) at the latch time;
* the running trial is stopped with that reason and its recording finalised
  (the ring still holds every tick the engine published);
* status fields that the engine owns are reported stale; commands that need the
  engine raise :class:`~console.live.events.EngineUnavailable` (HTTP 503);
* :meth:`EngineSupervision.restart_engine` brings up a fresh engine process in
  the safe idle state (no trial, no fault, the console's gains and controller).
"""

from __future__ import annotations

import threading
import time
from multiprocessing.connection import wait

from .events import Conflict, EngineUnavailable, Event

__all__ = ["EngineSupervision", "ENGINE_LOST"]

ENGINE_LOST = "engine_lost"
"""The console-side fault name of a lost engine (``/api/status`` ``fault``)."""


class EngineSupervision:
    """The watch thread, the ``engine_lost`` latch and the engine restart."""

    _engine_lost: dict | None = None
    _expect_exit = False
    engine_restarts = 0
    watch_period = 0.02
    """Seconds between status checks (process exit is seen at once, whatever this is)."""
    stall_timeout = 2.0
    """Seconds without a status update from the engine's control thread (one every 50 ms) before it
    counts as hung: long, so that a loaded host that delays the engine is not mistaken for a dead one."""

    # -- watching ----------------------------------------------------------------
    def _watch_loop(self, proc, stop: threading.Event) -> None:
        """One per engine process: exit (sentinel) and stall (status age) -> :meth:`_engine_gone`."""
        sentinel = proc.sentinel
        while not stop.is_set():
            if wait([sentinel], timeout=self.watch_period):
                if not (self._expect_exit or stop.is_set()):
                    proc.join(0.05)  # the pipe closes a moment before the exit status is there to reap
                    code = proc.exitcode
                    how = f"killed by signal {-code}" if code is not None and code < 0 else ("exit code unknown" if code is None else f"exit code {code}")
                    self._engine_gone(f"engine process {proc.pid} exited ({how})", pid=proc.pid, exitcode=code)
                return
            if not self.started or self._expect_exit:
                continue
            try:
                mono = float(self.status_block.read().get("mono", 0.0))
            except Exception:
                continue
            age = time.monotonic() - mono
            if mono > 0.0 and age > self.stall_timeout:
                self._engine_gone(f"engine process {proc.pid} stopped publishing its status ({age:.2f} s): hung, killed", pid=proc.pid, exitcode=None)
                try:
                    proc.kill()
                except Exception:
                    pass
                return

    def _engine_gone(self, reason: str, *, pid: int | None, exitcode: int | None) -> None:
        """Latch ``engine_lost``, announce it, stop the trial and finalise its recording."""
        with self._sup_lock:
            if self._engine_lost is not None:
                return
            t = time.time()
            self._engine_lost = {"time": t, "mono": time.monotonic(), "reason": reason, "pid": pid, "exitcode": exitcode}
            self.fault_detail = reason
        self._emit(Event(t, "fault", "supervisor", f"{ENGINE_LOST}: {reason}", {"fault": ENGINE_LOST, "pid": pid, "exitcode": exitcode, "detail": reason}))
        if self._trial is not None:
            try:
                self.stop_trial(source=ENGINE_LOST)
            except Conflict:
                pass

    # -- queries -----------------------------------------------------------------
    @property
    def engine_lost(self) -> dict | None:
        """When and why the engine was lost (None while it runs)."""
        return dict(self._engine_lost) if self._engine_lost is not None else None

    @property
    def engine_pid(self) -> int | None:
        proc = self._proc
        return proc.pid if proc is not None else None

    def require_engine(self) -> None:
        """Raise :class:`EngineUnavailable` unless the engine process runs (HTTP 503)."""
        lost = self._engine_lost
        if lost is not None:
            raise EngineUnavailable(f"the engine is gone ({ENGINE_LOST}: {lost['reason']}): restart it (POST /api/engine/restart)")
        if not self.started or not self.engine_alive:
            raise EngineUnavailable("the engine is not running: restart it (POST /api/engine/restart)")

    # -- restart -----------------------------------------------------------------
    def restart_engine(self, *, source: str = "api", timeout: float = 20.0) -> dict:
        """A fresh engine process in the safe idle state (no trial, no fault latched).

        Raises:
            Conflict: the engine runs (nothing to restart), or a trial runs.
        """
        with self._lock:
            if self._engine_lost is None and self.started and self.engine_alive:
                raise Conflict(f"the engine runs (pid {self.engine_pid}): nothing to restart")
            if self._trial is not None:
                self.stop_trial(source=source)
            old = self.engine_pid
            self._teardown_engine()
            self._engine_lost = None
            self._fault_code = 0
            self.fault_detail = ""
            self._status = {}
            self._spawn_engine(timeout)
            self.started = True
            if self.controller != "mip":
                self.client.call("set_mode", mode=self.controller, timeout=2.0)
            self.engine_restarts += 1
            pid = self.engine_pid
        self._emit(Event(time.time(), "engine", source, f"engine restarted (pid {old} -> {pid}): idle, no fault latched", {"pid": pid, "old_pid": old}))
        return {"engine_pid": pid, "fault": self.fault, "restarts": self.engine_restarts}

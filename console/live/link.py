"""The engine link and its supervision: start and stop the engine process, heartbeat, pump, status, faults.

A part of :class:`~console.live.runtime.Runtime`.  Threads:

* the **heartbeat** thread: one heartbeat to the engine every 100 ms.
* the **pump** thread (every ``pump_period``): drains the ring into the history
  buffer and the trial recorder, flushes the recorder (~100 ms), reads the engine
  status, turns fault changes into events and measures the slider->engine latency
  (gain command sent -> first tick that carries its sequence number).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import secrets
import threading
import time
from typing import Self

import numpy as np

from backend.safety import FAULT_CODES
from backend.telemetry import CommandClient, CommandError, SampleRing, StatusBlock

from .spec import EngineConfig
from .events import Conflict, Event
from .knobs import FAULT_NAMES

__all__ = ["EngineLink"]


class EngineLink:
    """The engine process, the shared memory, the heartbeat and pump threads, the fault latch."""

    # -- lifecycle -------------------------------------------------------------
    def start(self, timeout: float = 20.0) -> "Self":
        """Create the shared memory, start the engine process and the pump thread."""
        if self.started:
            return self
        tag = secrets.token_hex(4)
        self.ring = SampleRing(1 << 16, name=f"mipexo-ring-{os.getpid()}-{tag}")
        self.status_block = StatusBlock(name=f"mipexo-status-{os.getpid()}-{tag}")
        ctx = mp.get_context("spawn")
        cmd_rx, cmd_tx = ctx.Pipe(duplex=False)
        rep_rx, rep_tx = ctx.Pipe(duplex=False)
        cfg = EngineConfig(
            ring_name=self.ring.name,
            status_name=self.status_block.name,
            rate=self.rate,
            heartbeat_timeout=self.heartbeat_timeout,
            orphan_grace=self.orphan_grace,
        )
        from . import engine_proc

        self._proc = ctx.Process(target=engine_proc.main, args=(cfg, cmd_rx, rep_tx), name="mipexo-engine", daemon=True)
        self._proc.start()
        cmd_rx.close()
        rep_tx.close()
        self.client = CommandClient(cmd_tx, rep_rx)
        self.reader = self.ring.reader()
        self._pump = threading.Thread(target=self._pump_loop, name="mipexo-pump", daemon=True)
        self._pump.start()
        self._beat = threading.Thread(target=self._heartbeat_loop, name="mipexo-heartbeat", daemon=True)
        self._beat.start()
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.engine_info = self.client.call("ping", timeout=max(0.1, deadline - time.monotonic()))
                break
            except CommandError:
                if time.monotonic() > deadline or not self._proc.is_alive():
                    self.close()
                    raise
        self.started = True
        # the engine's store starts at the defaults; give it the console's
        self.client.call("gains", values=self.gains.current.to_dict(), seq=0, source="console")
        return self

    def close(self) -> None:
        """Stop any trial (closing its recording), stop the engine process, free the shared memory."""
        if self._stop.is_set():
            return
        try:
            if self._trial is not None:
                self.stop_trial(source="shutdown")
        except Exception:
            pass
        try:
            if self.client is not None and self._proc is not None and self._proc.is_alive():
                self.client.call("shutdown", timeout=2.0)
        except CommandError:
            pass
        self._stop.set()
        if self._proc is not None:
            self._proc.join(3.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(2.0)
        if self.client is not None:
            self.client.close()
        if self._recorder is not None:
            self._recorder.close("console closed")
            self._recorder = None
        for seg in (self.ring, self.status_block):
            if seg is not None:
                seg.close()
        self.started = False

    def __enter__(self) -> "Self":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def engine_alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    # -- safety ------------------------------------------------------------------
    def estop(self, *, source: str = "api", reason: str = "") -> dict:
        """Latch the e-stop (zero torque within one tick)."""
        self.client.call("estop", reason=reason or f"e-stop by {source}", timeout=2.0)
        self._fault_code = FAULT_CODES["estop"]
        self.fault_detail = reason or f"e-stop by {source}"
        self._emit(Event(time.time(), "fault", source, "E-STOP latched" + (f": {reason}" if reason else "")))
        return {"fault": "estop"}

    def reset_fault(self, *, source: str = "api") -> dict:
        """Clear the latch (refused while a trial runs)."""
        if self._trial is not None:
            raise Conflict("stop the trial before resetting the fault latch")
        try:
            self.client.call("reset", timeout=2.0)
        except CommandError as exc:
            raise Conflict(str(exc)) from exc
        self._fault_code = 0
        self.fault_detail = ""
        self._status["fault_code"] = 0.0
        self._emit(Event(time.time(), "fault", source, "fault latch reset"))
        return {"fault": None}

    @property
    def fault(self) -> str | None:
        code = self._fault_code
        return None if code == 0 else FAULT_NAMES.get(code, f"code {code}")

    # -- status ------------------------------------------------------------------
    def engine_status(self) -> dict[str, float]:
        return self.status_block.read() if self.status_block is not None else {}
    # -- pump --------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        """Every 100 ms, in its own thread: recorder I/O in the pump must not starve the engine's watchdog."""
        while not self._stop.wait(0.1):
            try:
                self.client.send("heartbeat")
            except CommandError:
                pass

    def _pump_loop(self) -> None:
        mono = time.monotonic
        last_flush = mono()
        last_status = 0.0
        lost_seen = 0
        reader = self.reader
        while not self._stop.is_set():
            now = mono()
            recs = reader.poll()
            lost = reader.lost - lost_seen
            lost_seen = reader.lost
            if len(recs):
                self.history.extend(recs)
                self._match_gain_latency(recs)
            rec = self._recorder
            if rec is not None and (len(recs) or lost):
                mine = recs[recs["trial"] == self._rec_trial] if len(recs) else recs
                rec.add(mine, lost_before=lost)
            if rec is not None and now - last_flush >= 0.1:
                try:
                    rec.flush()
                except Exception as exc:
                    self._emit(Event(time.time(), "fault", "recorder", f"recorder error: {exc}"))
                last_flush = now
            if now - last_status >= 0.05:
                self._read_status()
                last_status = now
            self._stop.wait(self.pump_period)

    def _match_gain_latency(self, recs: np.ndarray) -> None:
        pend = self._gain_pending
        if not pend:
            return
        seqs = recs["gain_seq"]
        top = int(seqs[-1])
        while pend and pend[0][0] <= top:
            seq, t_sent = pend.popleft()
            i = int(np.argmax(seqs >= seq))
            t_applied = float(recs["mono"][i])
            self.gain_latencies.append(t_applied - t_sent)
            self.gain_log.append((seq, t_sent, t_applied))

    def _read_status(self) -> None:
        if self.status_block is None:
            return
        st = self.status_block.read()
        self._status = st
        code = int(st.get("fault_code", 0))
        if code != self._fault_code:
            self._fault_code = code
            if code:
                try:
                    info = self.client.call("fault_info", timeout=1.0)
                    self.fault_detail = info.get("detail") or ""
                except CommandError:
                    self.fault_detail = ""
                detail = f" ({self.fault_detail})" if self.fault_detail else ""
                self._emit(Event(time.time(), "fault", "engine", f"fault latched: {self.fault}{detail}", {"code": code, "detail": self.fault_detail}))
            else:  # a reset (announced by reset_fault)
                self.fault_detail = ""

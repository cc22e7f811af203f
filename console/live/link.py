"""The engine link: start and stop the engine process, heartbeat, pump, status, faults.

A part of :class:`~console.live.runtime.Runtime`; its supervision (the watch
thread, ``engine_lost``, restart) is :mod:`console.live.supervision`.  Threads,
one set per engine process (a restart starts a new set):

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

from .events import Conflict, Event
from .knobs import FAULT_NAMES
from .spec import RING_JOINTS, EngineConfig
from .supervision import ENGINE_LOST

__all__ = ["EngineLink"]


class EngineLink:
    """The engine process, the shared memory, the heartbeat and pump threads, the fault latch."""

    # -- lifecycle -------------------------------------------------------------
    def start(self, timeout: float = 20.0) -> "Self":
        """Create the shared memory, start the engine process and its pump, heartbeat and watch threads."""
        if self.started:
            return self
        # rerun is a native library whose first import can hold the GIL for ~1 s on a loaded host:
        # import it now, before the engine's heartbeat watchdog runs, not at the first recorded trial
        import console.recording.recorder  # noqa: F401

        self._spawn_engine(timeout)
        self.started = True
        return self

    def _spawn_engine(self, timeout: float) -> None:
        """One engine process with its own shared memory, client and threads (a restart makes a new set)."""
        tag = secrets.token_hex(4)
        self.ring = SampleRing(1 << 16, name=f"mipexo-ring-{os.getpid()}-{tag}", dtype=self.sample_dtype)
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
            joints=RING_JOINTS,
        )
        from . import engine_proc

        self._expect_exit = False
        self._gen_stop = stop = threading.Event()
        self._proc = ctx.Process(target=engine_proc.main, args=(cfg, cmd_rx, rep_tx), name="mipexo-engine", daemon=True)
        self._proc.start()
        cmd_rx.close()
        rep_tx.close()
        self.client = CommandClient(cmd_tx, rep_rx)
        self.reader = self.ring.reader()
        self._threads = [
            threading.Thread(target=self._pump_loop, args=(self.reader, stop), name="mipexo-pump", daemon=True),
            threading.Thread(target=self._heartbeat_loop, args=(self.client, stop), name="mipexo-heartbeat", daemon=True),
            threading.Thread(target=self._watch_loop, args=(self._proc, stop), name="mipexo-watch", daemon=True),
        ]
        for th in self._threads:
            th.start()
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.engine_info = self.client.call("ping", timeout=max(0.1, deadline - time.monotonic()))
                break
            except CommandError:
                if time.monotonic() > deadline or not self._proc.is_alive():
                    self._teardown_engine()
                    raise
        # the engine's store starts at the defaults; give it the console's
        self.client.call("gains", values=self.gains.current.to_dict(), seq=0, source="console")

    def _teardown_engine(self) -> None:
        """Stop the engine process (politely, then by force), its threads, client and shared memory."""
        self._expect_exit = True
        proc = self._proc
        try:
            if self.client is not None and proc is not None and proc.is_alive():
                self.client.call("shutdown", timeout=2.0)
        except CommandError:
            pass
        stop = getattr(self, "_gen_stop", None)
        if stop is not None:
            stop.set()
        if proc is not None:
            proc.join(3.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(2.0)
            if proc.is_alive():
                proc.kill()
                proc.join(2.0)
        for th in getattr(self, "_threads", []):
            if th is not threading.current_thread():
                th.join(2.0)
        self._threads = []
        if self.client is not None:
            self.client.close()
        for seg in (self.ring, self.status_block):
            if seg is not None:
                seg.close()
        self.ring = self.status_block = None

    def close(self) -> None:
        """Stop any trial (closing its recording), stop the engine process, free the shared memory."""
        if self._stop.is_set():
            return
        try:
            if self._trial is not None:
                self.stop_trial(source="shutdown")
        except Exception:
            pass
        self._stop.set()
        self._teardown_engine()
        if self._recorder is not None:
            self._recorder.close("console closed", timeout=2.0)
            self._recorder = None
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
        """Latch the e-stop (zero torque within one tick).  EngineUnavailable if the engine is gone."""
        self.require_engine()
        self.client.call("estop", reason=reason or f"e-stop by {source}", timeout=2.0)
        self._fault_code = FAULT_CODES["estop"]
        self.fault_detail = reason or f"e-stop by {source}"
        self._emit(Event(time.time(), "fault", source, "E-STOP latched" + (f": {reason}" if reason else "")))
        return {"fault": "estop"}

    def reset_fault(self, *, source: str = "api") -> dict:
        """Clear the latch (refused while a trial runs)."""
        if self._trial is not None:
            raise Conflict("stop the trial before resetting the fault latch")
        if self._engine_lost is not None:
            raise Conflict(f"{ENGINE_LOST} is latched: restart the engine (POST /api/engine/restart)")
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
        if self._engine_lost is not None:
            return ENGINE_LOST
        code = self._fault_code
        return None if code == 0 else FAULT_NAMES.get(code, f"code {code}")

    # -- status ------------------------------------------------------------------
    # -- pump --------------------------------------------------------------------
    def _heartbeat_loop(self, client: CommandClient, stop: threading.Event) -> None:
        """Every 100 ms, in its own thread: the pump must never starve the engine's watchdog."""
        while not stop.wait(0.1):
            try:
                client.send("heartbeat")
            except CommandError:
                pass

    def _pump_loop(self, reader, stop: threading.Event) -> None:
        mono = time.monotonic
        last_flush = mono()
        last_status = 0.0
        lost_seen = 0
        while not stop.is_set():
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
            if now - last_status >= 0.05 and self._engine_lost is None:
                self._read_status()
                last_status = now
            self.pumped = reader.pos
            stop.wait(self.pump_period)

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

"""CanPlant's frame traffic: operator actions, CAN log, diagnostics, sending and the reader thread's frame checks."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import can
import numpy as np

from ..safety import FAULT_CODES
from ._codec import REJECT_KINDS
from ._faults import HOST_STATE, CanFault, _Joint, group_rejects
from ._log import CanLog
from ._session import SESSION_REQUEST_ID, SESSION_RESPONSE_ID

__all__ = ["CanPlantIO"]


class CanPlantIO:
    """CanPlant's frame traffic: operator actions, CAN log, diagnostics, sending and the reader thread's frame checks. (a part of :class:`CanPlant`)."""

    # -- operator actions ------------------------------------------------------
    def send_estop(self, active: bool = True) -> None:
        """Send an EStop frame (source: host console); the rig latches zero torque."""
        self._tx_estop_alive = (self._tx_estop_alive + 1) & 0xF
        self._send("EStop", self.codec.encode("EStop", {"EStopActive": int(active), "Source": 0}, self._tx_estop_alive))

    def start_log(self, path: str | Path) -> Path:
        """Write every frame sent and received from now on to ``path`` (``.blf``, ``.log``, ``.asc``).

        A log already open is closed first.  Returns the path.
        """
        self.stop_log()
        self._log = CanLog(path)
        return self._log.path

    def stop_log(self) -> int:
        """Close the log (if any); returns the number of frames written (failures add to counters["log_errors"])."""
        log, self._log = self._log, None
        if log is None:
            return 0
        written = log.close()
        self.counters["log_errors"] += log.errors
        return written

    @property
    def log_path(self) -> Path | None:
        """The open log file, if any."""
        return self._log.path if self._log is not None else None

    # -- diagnostics -----------------------------------------------------------
    def rtt_stats(self) -> dict[str, float]:
        """TorqueCommand sent -> answering JointState decoded (ms): n, p50, p99, max."""
        n = min(self._rtt_n, self._rtt.size)
        if n == 0:
            return {"n": 0, "p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
        r = self._rtt[:n] * 1e3
        return {"n": int(self._rtt_n), "p50_ms": float(np.percentile(r, 50)), "p99_ms": float(np.percentile(r, 99)), "max_ms": float(r.max())}

    @property
    def missed_periods(self) -> int:
        """Consecutive reads without a new valid JointState, up to the last read (0: the last read had one)."""
        return self._missed

    def rejected(self) -> int:
        """Frames rejected so far (all REJECT_KINDS)."""
        return sum(self.counters[k] for k in REJECT_KINDS)

    def diagnostics(self) -> dict[str, Any]:
        """A snapshot for the console and the recording: counters, watchdog, round trip, log."""
        return {
            "counters": dict(self.counters),
            "rejected": self.rejected(),
            "missed_periods": self._missed,
            "max_missed_periods": self.max_missed,
            "rtt": self.rtt_stats(),
            "last_fault": self.last_fault,
            "last_reject": self._last_reject,
            "log": {"path": str(self._log.path), "written": self._log.written, "errors": self._log.errors} if self._log is not None else None,
            "bus": f"{self.interface}:{self.channel}" if self._external_bus is None else str(getattr(self._external_bus, "channel_info", "external")),
            "session": self.session_info(),
            "rejected_by_kind": self.rejects_by_kind(),
        }

    def status_fields(self) -> dict[str, float]:
        """Cheap flat numbers for a status block polled from the control thread (no percentiles).

        ``can_rtt_max_ms`` is the largest round trip since the previous call.
        """
        c = self.counters
        rtt_max, self._rtt_window_max = self._rtt_window_max, 0.0
        g = group_rejects(c)
        rig = self._rig_rejects
        return {
            "can_rej_auth": float(g["auth"]),
            "can_rej_replay": float(g["replay"]),
            "can_rej_stale": float(g["stale"]),
            "can_rej_malformed": float(g["malformed"]),
            "can_rig_rej_auth": float(rig[0]),
            "can_rig_rej_replay": float(rig[1]),
            "can_rig_rej_malformed": float(rig[2]),
            "can_rx": float(c["rx_frames"]),
            "can_valid": float(c["valid"]),
            "can_rejected": float(self.rejected()),
            "can_unknown_id": float(c["unknown_id"]),
            "can_lost": float(c["lost_frames"]),
            "can_bus_errors": float(c["bus_error"]),
            "can_tx_errors": float(c["tx_errors"]),
            "can_missed": float(self._missed),
            "can_rtt_last_ms": self._rtt_last * 1e3,
            "can_rtt_max_ms": rtt_max * 1e3,
        }

    def describe(self) -> dict[str, Any]:
        return {"kind": "can", "interface": self.interface, "channel": self.channel, "bitrate": self.bitrate, "dt": self.dt, "config": self.config.to_dict()}

    # -- internals -------------------------------------------------------------
    def _fault(self, reason: str) -> CanFault:
        self.last_fault = reason
        return CanFault(reason)

    def _send(self, name: str, data: bytearray) -> None:
        """Send one protocol frame: secured (CAN FD, freshness + MAC) once the session is up."""
        fid = self._spec[name].frame_id
        sec = self._secure
        if sec is None:
            self._send_raw(fid, data, fd=False)
            return
        with self._send_lock:  # the freshness value is taken under the same lock as the send order
            self._send_raw(fid, sec.protect(fid, data), fd=True, locked=True)

    def _send_raw(self, fid: int, data: bytes | bytearray, *, fd: bool, locked: bool = False) -> None:
        bus = self._bus
        if bus is None:
            raise self._fault("can_send_error: bus not open")
        msg = can.Message(arbitration_id=fid, data=data, is_extended_id=False, is_fd=fd, bitrate_switch=fd, timestamp=time.time(), is_rx=False)
        name = self.codec.by_id[fid].name
        try:
            if locked:
                bus.send(msg, timeout=self.dt)
            else:
                with self._send_lock:
                    bus.send(msg, timeout=self.dt)
        except Exception as exc:
            self.counters["tx_errors"] += 1
            raise self._fault(f"can_send_error: {name}: {type(exc).__name__}: {exc}") from None
        self.counters["tx_frames"] += 1
        log = self._log
        if log is not None:
            log.put(msg)

    def _send_heartbeat(self, state: str) -> None:
        self._tx_hb_alive = (self._tx_hb_alive + 1) & 0xF
        code = 0
        if state == "fault":  # the code of the plant's own fault (backend.safety.FAULT_CODES), else 255: the engine's, see the console
            code = FAULT_CODES.get(self.last_fault.split(":", 1)[0], 255) if self._in_fault else 255
        self._send("HostHeartbeat", self.codec.encode("HostHeartbeat", {"State": HOST_STATE[state], "FaultCode": code}, self._tx_hb_alive))

    def _on_message(self, msg: can.Message) -> None:
        """Reader thread: check one frame, then log it (rejected frames too: they are the evidence)."""
        try:
            self._handle(msg)
        finally:
            log = self._log
            if log is not None:
                log.put(msg)

    def _on_error(self, exc: BaseException, where: str) -> None:
        """Reader thread: an exception from recv() or from checking a frame; the next read() faults."""
        self.counters["bus_error"] += 1
        prefix = "" if where == "recv" else "reader: "
        self._bus_error = f"{prefix}{type(exc).__name__}: {exc}"

    def _reject(self, kind: str) -> None:
        self.counters[kind] += 1
        self._rejects += 1
        self._last_reject = kind

    def _handle(self, msg: can.Message) -> None:
        counters = self.counters
        counters["rx_frames"] += 1
        fid = msg.arbitration_id
        data = msg.data
        if not (msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame):
            if fid == SESSION_RESPONSE_ID or fid == SESSION_REQUEST_ID:
                self._on_session_frame(fid, bytes(data))
                return
            if fid in self.codec.own_only:
                self._reject("unexpected_id")  # a second master sends on our IDs
                return
            if fid in self.codec.secured:
                sec = self._secure
                if sec is None:
                    self._reject("unauthenticated")
                    return
                kind, data = sec.verify(fid, data, self.codec.by_id[fid].length)
                if kind is not None:
                    self._reject(kind)
                    return
        kind, spec, values, alive = self.codec.check(fid, data, is_extended=msg.is_extended_id, is_error=msg.is_error_frame, is_remote=msg.is_remote_frame)
        if kind is not None:
            if kind == "unknown_id":
                counters["unknown_id"] += 1
            else:
                self._reject(kind)
            return
        kind, lost = self._alive.check(fid, alive)
        if kind is not None:
            self._reject(kind)
            return
        if fid == self._id_ps:
            # PilotState opens the rig cycle and dates it: CmdEcho = the last command the rig applied
            echo = int(values["CmdEcho"])
            if self._tx_count and ((self._tx_alive - echo) & 0xF) > self.config.max_age:
                self._cycle_stale = True
                self._reject("stale")
                return
            self._cycle_stale = False
            self._cycle_echo = echo
            counters["lost_frames"] += lost
            counters["valid"] += 1
            self._seq += 1
            self._pilot = (self._seq, values["ThighAngle"], values["ThighVelocity"])
            return
        if fid == self._id_js:
            if self._cycle_stale:  # closes a cycle whose PilotState was stale
                self._cycle_stale = False
                self._reject("stale")
                return
            counters["lost_frames"] += lost
            counters["valid"] += 1
            echo, self._cycle_echo = self._cycle_echo, None
            if echo is not None:
                sent = self._sent_at[echo]
                if sent:
                    self._sent_at[echo] = 0.0
                    rtt = time.perf_counter() - sent
                    self._rtt_last = rtt
                    if rtt > self._rtt_window_max:
                        self._rtt_window_max = rtt
                    if self._rtt.size:
                        self._rtt[self._rtt_n % self._rtt.size] = rtt
                        self._rtt_n += 1
            self._seq += 1
            js = _Joint(self._seq, values["Angle"], values["Velocity"], values["InteractionTorque"], int(values["Status"]))
            with self._cond:
                self._js = js
                self._cond.notify_all()
            return
        counters["lost_frames"] += lost
        counters["valid"] += 1
        self._seq += 1
        if fid == self._id_gait:
            self._gait = (int(values["StrideCount_L"]), int(values["HeelStrike_L"]), bool(values["Stance_L"]))
        elif fid == self._id_hb:
            self._rig_hb = (self._seq, int(values["State"]), int(values["FaultCode"]))
            self._rig_rejects = (int(values["RejectedAuth"]), int(values["RejectedReplay"]), int(values["RejectedMalformed"]))
        elif fid == self._id_estop:
            if int(values["Source"]) != 0:  # our own e-stop echoed by a bridge is not the rig's
                self._rig_estop = (bool(values["EStopActive"]), int(values["Source"]))

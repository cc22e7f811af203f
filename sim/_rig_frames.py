"""The rig's frames: what it sends each cycle (with the injected faults) and how it handles what it receives."""

from __future__ import annotations

import math
import time

import can

from backend.can_rig import HOST_STATE, RIG_FAULT, SESSION_REQUEST_ID, SESSION_RESPONSE_ID
from backend.types import STATUS_ESTOP

__all__ = ["RigFrames", "RIG_FAULT"]


class RigFrames:
    """The rig's frames: what it sends each cycle (with the injected faults) and how it handles what it receives. (a part of :class:`RigEmulator`)."""

    def _gait(self, t: float, event: int) -> dict:
        pilot = self.plant.pilot
        frac = (pilot.phase(t) / (2.0 * math.pi)) % 1.0 if hasattr(pilot, "phase") else 0.0
        stance = frac < self.config.stance_fraction
        if event:
            self._stride = (self._stride + 1) & 0xFF
        prev_stance = self._gait_prev[2] if self._gait_prev is not None else stance
        toe_off = int(prev_stance and not stance)
        return {"HeelStrike_L": int(event), "ToeOff_L": toe_off, "Stance_L": int(stance), "StrideCount_L": self._stride}

    def _emit_cycle(self, state) -> None:
        batch = getattr(self._bus, "batch", None)  # RemoteRigServer: the whole cycle in one write
        if batch is None:
            self._emit_cycle_frames(state)
            return
        try:
            with batch():
                self._emit_cycle_frames(state)
        except Exception:
            self.counters["bus_error"] += 1

    def _emit_cycle_frames(self, state) -> None:
        step = self._step
        if self._delayed:
            due = [d for d in self._delayed if d[0] <= step]
            if due:
                self._delayed = [d for d in self._delayed if d[0] > step]
                for _, fid, data in due:
                    self._send_raw(fid, data)
        g = self._faults.get("garbage")
        if g is not None and g.active(step):
            self._send_garbage(g.per_step)
        self._emit("PilotState", {"ThighAngle": state.theta_h, "ThighVelocity": state.dtheta_h, "ShankAngle": math.nan, "CmdEcho": self._cmd[2]})
        gait = self._gait(state.t, state.gait_event)
        key = (gait["HeelStrike_L"], gait["ToeOff_L"], gait["Stance_L"], gait["StrideCount_L"])
        if step % self.config.gait_every == 0 or key != self._gait_prev:
            self._emit("GaitEvent", gait)
        self._gait_prev = key
        if step % self.config.heartbeat_every == 0:
            self._emit_heartbeat()
            if self._estop:
                self._send_estop()
        status = STATUS_ESTOP if self._estop else 0
        self._emit("JointState", {"Angle": state.theta, "Velocity": state.dtheta, "InteractionTorque": state.tau_h, "Status": status})

    def _emit_heartbeat(self) -> None:
        if self._rig_fault or self._estop:
            st, code = HOST_STATE["fault"], self._rig_fault or RIG_FAULT["estop"]
        else:
            st, code = (HOST_STATE["running"] if self._cmd[1] else HOST_STATE["ready"]), 0
        self._emit("RigHeartbeat", {"State": st, "FaultCode": code, **self._rej_fields()})

    def _send_estop(self) -> None:
        self._emit("EStop", {"EStopActive": int(self._estop), "Source": self._estop_source or 1})

    # -- frames out ------------------------------------------------------------
    def _emit(self, name: str, values: dict) -> None:
        step = self._step
        faults = self._faults
        f = faults.get("silent")
        if f is not None and f.active(step):
            self.counters["suppressed"] += 1
            return
        f = faults.get("freeze")
        if f is not None and f.active(step) and name in f.messages:
            alive = self._frozen.setdefault(name, self._tx_alive[name])
        else:
            self._frozen.pop(name, None)
            self._tx_alive[name] = alive = (self._tx_alive[name] + 1) & 0xF
        f = faults.get("drop")  # lost on the wire: its counter value is gone too
        if f is not None and f.active(step) and name in f.messages and (f.prob >= 1.0 or self._rng.random() < f.prob):
            self.counters["suppressed"] += 1
            return
        data = self.codec.encode(name, values, alive, sna_if_invalid=True)
        f = faults.get("corrupt")
        if f is not None and f.active(step) and name in f.messages:
            data[-1] ^= 0xA5  # the PDU's CRC: the MAC (taken after) is good, the checksum is not
        fid = self._ids[name]
        data = self._protect(fid, data)
        if data is None:  # no session: the rig has no key to speak with
            self.counters["unpaired"] += 1
            return
        f = faults.get("delay")
        if f is not None and f.active(step) and name in f.messages and f.steps > 0:
            self._delayed.append((step + f.steps, fid, data))
            return
        self._send_raw(fid, data)

    def _send_garbage(self, n: int) -> None:
        rng = self._rng
        for _ in range(n):
            r = rng.random()
            ext = False
            if r < 0.25:  # an ID nobody owns
                fid = rng.choice(self._foreign_ids)
                data = bytearray(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))
            elif r < 0.35:  # extended ID
                fid, ext = rng.getrandbits(29), True
                data = bytearray(rng.getrandbits(8) for _ in range(8))
            elif r < 0.65:  # a rig ID, wrong length
                fid = rng.choice(self._rig_ids)
                good = self.codec.by_id[fid].length
                dlc = rng.choice([d for d in range(9) if d != good])
                data = bytearray(rng.getrandbits(8) for _ in range(dlc))
            elif r < 0.8:  # a rig ID, its classic length, random payload (not a secured frame)
                fid = rng.choice(self._rig_ids)
                data = bytearray(rng.getrandbits(8) for _ in range(self.codec.by_id[fid].length))
            else:  # a rig ID, a secured frame's length, random payload (a forged MAC)
                fid = rng.choice(self._rig_ids)
                data = bytearray(rng.getrandbits(8) for _ in range(20))
            self.counters["garbage"] += 1
            self._send_raw(fid, data, extended=ext)

    def _send_raw(self, fid: int, data: bytearray, *, extended: bool = False) -> None:
        bus = self._bus
        if bus is None:
            return
        msg = can.Message(arbitration_id=fid, data=data, is_extended_id=extended, is_fd=len(data) > 8, bitrate_switch=len(data) > 8, timestamp=time.time())
        try:
            with self._send_lock:
                bus.send(msg)
            self.counters["tx_frames"] += 1
        except Exception:
            self.counters["bus_error"] += 1

    # -- frames in -------------------------------------------------------------
    def _on_error(self, exc: BaseException, where: str) -> None:
        self.counters["bus_error"] += 1

    def _handle(self, msg: can.Message) -> None:
        self.counters["rx_frames"] += 1
        fid = msg.arbitration_id
        data = msg.data
        if not (msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame):
            if fid == SESSION_REQUEST_ID:
                self._on_session_request(bytes(data))
                return
            if fid == SESSION_RESPONSE_ID:  # only this rig may send one: another rig (or a spoofer) on the bus
                self._host_reject("unexpected_id", host_id=False)
                return
            if fid in self.codec.secured and fid not in self.codec.own_only:
                data = self._verify_host(fid, data)
                if data is None:
                    return
        kind, spec, values, alive = self.codec.check(fid, data, is_extended=msg.is_extended_id, is_error=msg.is_error_frame, is_remote=msg.is_remote_frame)
        if kind is not None:
            if kind == "unknown_id":
                self.counters["unknown_id"] += 1
            else:
                self._host_reject(kind, host_id=fid not in self.codec.own_only)
            return
        name = spec.name
        if name == "HostHeartbeat" and int(values["State"]) == HOST_STATE["boot"]:
            self.counters["valid"] += 1
            self._rej_times.clear()
            self._boot()  # authenticated: it re-arms the drive
            self._alive.check(fid, alive)
            return
        kind, _ = self._alive.check(fid, alive)
        if kind is not None:
            self._host_reject(kind)
            return
        self.counters["valid"] += 1
        with self._lock:
            if name == "HostHeartbeat":
                state = int(values["State"])
                if state == HOST_STATE["reset"]:
                    self.counters["resets"] += 1
                    self._rig_fault = 0
                    self._rej_times.clear()
                    self._emit_heartbeat()  # the host ignores our fault state until this one
                elif state == HOST_STATE["fault"]:
                    self._latch("host_fault", f"the host reports fault code {int(values['FaultCode'])}")
                elif state == HOST_STATE["stopped"]:
                    self._secure, self._bound = None, False  # the session ends: a next host may pair
            if name == "TorqueCommand":
                self.counters["commands"] += 1
                self._cmd = (float(values["Torque_J0"]), bool(values["Enable"]), alive, self._step)
                if self.config.clock == "command" and self._state is not None:
                    self._advance()
            elif name == "HostHeartbeat":
                self._last_host_hb = self._step
            elif name == "EStop" and int(values["Source"]) == 0:
                self._estop = bool(values["EStopActive"])
                self._estop_source = 0

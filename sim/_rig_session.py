"""The rig's side of the paired session: its identity, the handshake, secured frames, the drive latch.

A part of :class:`~sim.rig_emulator.RigEmulator` (docs/CAN.md, "Session").
The rig disables its drive, latched until an authenticated Reset or Boot
from the host, when the host's heartbeat reports a fault (``host_fault``),
when host frames stop (``command_timeout``), and when rejected host frames
pass ``reject_limit`` within ``reject_window_s`` (``integrity``).  While a
host's session is live, a second host's SessionRequest is refused (``busy``)
and counted in ``counters["refused_hosts"]``.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque

from backend.can_rig import RIG_FAULT, LegIdentity, SecureChannel
from backend.can_rig._session import (
    PROTOCOL_VERSION,
    SESSION_RESPONSE_ID,
    pack_response,
    parse_request,
    session_key,
)

__all__ = ["RigSession", "leg_identity"]

_GROUP = {"unauthenticated": "auth", "bad_mac": "auth", "replay": "replay"}


def leg_identity(leg, sensors=None, *, preset: str | None = None) -> LegIdentity:
    """The :class:`~backend.can_rig.LegIdentity` of a simulated leg (``sim.leg.LegParams``, ``sim.plant.SensorParams``).

    The digest covers the exoskeleton's model (J, B, m, l, g, length), the
    encoder, the measurement delay and the actuator's torque limit; not the
    pilot's coupling (k_c, k_b: a simulation knob) nor noise levels and seeds.
    ``preset`` None: the name of the :data:`sim.rig_like.PRESETS` entry with
    the same digest, else ``custom``.
    """
    params = {k: float(getattr(leg, k)) for k in ("J", "B", "m", "l", "g", "length")}
    if sensors is not None:
        params["encoder_counts"] = float(sensors.encoder_counts)
        params["delay_ticks"] = float(sensors.delay_ticks)
        params["torque_limit"] = float(sensors.torque_limit) if sensors.torque_limit > 0 else math.inf
    else:
        params["torque_limit"] = math.inf
    if preset is None:
        from .rig_like import PRESETS

        probe = LegIdentity.from_params("custom", params)
        preset = next((name for name, (lg, sn) in PRESETS.items() if leg_identity(lg, sn, preset=name).digest == probe.digest), "custom")
    return LegIdentity.from_params(preset, params)


class RigSession:
    """The rig's session state and checks (a part of :class:`RigEmulator`)."""

    def _init_session(self, pairing_key: bytes, rig_id: str) -> None:
        self._pairing_key = pairing_key
        self.rig_id = rig_id
        self.identity = leg_identity(self.plant.leg, getattr(self.plant, "sensors", None))
        self._secure: SecureChannel | None = None
        self._bound = False  # a secured host frame arrived in this session
        self._last_host_auth = -math.inf  # monotonic time of the last authenticated host frame
        self._rej_times: deque[float] = deque()
        self._rej = {"auth": 0, "replay": 0, "malformed": 0}  # this session's rejects of host frames (RigHeartbeat)
        self._tx_session_alive = 0
        self.events: deque[str] = deque(maxlen=100)
        """What the rig noticed (refused hosts, latches), newest last; the CLI prints them."""

    # -- handshake (reader thread) -----------------------------------------------
    def _on_session_request(self, data: bytes) -> None:
        kind, version, nonce = parse_request(self._pairing_key, data)
        if kind is not None:
            self._host_reject(kind)
            return
        c = self.config
        now = time.monotonic()
        if version != PROTOCOL_VERSION:
            status = "version_mismatch"
        elif self._bound and now - self._last_host_auth < c.session_timeout_s:
            status = "busy"
            self.counters["refused_hosts"] += 1
            self.events.append(f"refused a second host: paired with a host heard {1e3 * (now - self._last_host_auth):.0f} ms ago")
        else:
            status = "accepted"
        rig_nonce = os.urandom(16)
        if status == "accepted":
            with self._lock:
                self._secure = SecureChannel(session_key(self._pairing_key, nonce, rig_nonce, self.rig_id, self.identity))
                self._bound = False
                self._rej = dict.fromkeys(self._rej, 0)
                self._cmd = (0.0, False, 0, -(10**9))  # a new session starts with the drive off
                self.counters["sessions"] += 1
        self._tx_session_alive = (self._tx_session_alive + 1) & 0xF
        self._send_raw(SESSION_RESPONSE_ID, pack_response(self._pairing_key, nonce, rig_nonce, status=status, rig_id=self.rig_id, leg=self.identity, alive=self._tx_session_alive))

    def _verify_host(self, fid: int, data) -> bytes | None:
        """The PDU of an authentic, fresh host frame; None (counted) otherwise."""
        sec = self._secure
        if sec is None:
            self._host_reject("unauthenticated")
            return None
        kind, pdu = sec.verify(fid, data, self.codec.by_id[fid].length)
        if kind is not None:
            self._host_reject(kind)
            return None
        self._bound = True
        self._last_host_auth = time.monotonic()
        return pdu

    def _host_reject(self, kind: str, *, host_id: bool = True) -> None:
        """Count a rejected frame; past the rate threshold of rejected *host* frames the drive latches off (``integrity``).

        ``host_id`` False: a frame on one of the rig's own IDs (someone forging the rig
        toward the host): counted; the host rejects those itself and faults.
        """
        c = self.config
        self.counters["rejected"] += 1
        group = _GROUP.get(kind, "malformed")
        self.counters["rej_" + group] += 1
        self._rej[group] += 1
        if not c.reject_limit or not host_id:
            return
        now = time.monotonic()
        q = self._rej_times
        q.append(now)
        while q and now - q[0] > c.reject_window_s:
            q.popleft()
        if len(q) >= c.reject_limit and self._rig_fault != RIG_FAULT["integrity"]:
            with self._lock:
                self._latch("integrity", f"{len(q)} rejected frames within {c.reject_window_s * 1e3:g} ms (last: {kind})")

    def _latch(self, code: str, why: str) -> None:
        """Drive off until an authenticated Reset or Boot (call with the simulation lock held)."""
        if not self._rig_fault:
            self._rig_fault = RIG_FAULT[code]
            self.counters["latches"] += 1
            self.events.append(f"drive disabled: {code}: {why}")

    def _protect(self, fid: int, pdu) -> bytearray | None:
        sec = self._secure
        return None if sec is None else sec.protect(fid, pdu)

    def _rej_fields(self) -> dict[str, int]:
        r = self._rej
        return {"RejectedAuth": min(r["auth"], 0xFFFF), "RejectedReplay": min(r["replay"], 0xFF), "RejectedMalformed": min(r["malformed"], 0xFFFF)}

    # -- host frames stop (command clock: nothing else measures time) ------------
    def _start_host_watch(self) -> None:
        if self.config.clock == "command" and self.config.host_timeout_s > 0:
            th = threading.Thread(target=self._host_watch, name="rig-host-watch", daemon=True)
            th.start()
            self._threads.append(th)

    def _host_watch(self) -> None:
        limit = self.config.host_timeout_s
        while self._running:
            time.sleep(limit / 4)
            gap = time.monotonic() - self._last_host_auth
            if self._bound and self._cmd[1] and gap > limit:
                with self._lock:
                    self._latch("command_timeout", f"no authenticated host frame for {gap * 1e3:.0f} ms")

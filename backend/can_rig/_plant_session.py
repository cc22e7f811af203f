"""CanPlant's side of the paired session: the handshake, the rig's identity, secured frames, the rig's reset.

A part of :class:`~backend.can_rig.CanPlant` (docs/CAN.md, "Session").
"""

from __future__ import annotations

import os
import time
from typing import Any

from ._codec import frame_crc
from ._faults import group_rejects
from ._secoc import SecureChannel
from ._session import (
    PROTOCOL_VERSION,
    SESSION_REQUEST_ID,
    LegIdentity,
    SessionOffer,
    key_id,
    pack_request,
    parse_response,
    session_key,
)

__all__ = ["CanPlantSession"]

_REQUEST_EVERY = 0.1  # s between SessionRequests while no answer came (the transport may still be connecting)


class CanPlantSession:
    """The handshake and the secured channel of a CanPlant (a part of :class:`CanPlant`)."""

    # -- handshake (control thread, from start()) --------------------------------
    def _pair(self) -> None:
        """Run the session handshake; on success every frame from now on is secured.

        Raises:
            CanFault: ``can_session`` (refused: version, leg, a rig paired with
                another host), ``can_no_rig`` (no answer within start_timeout).
        """
        nonce = os.urandom(16)
        self._host_nonce = nonce
        deadline = time.perf_counter() + self.config.start_timeout
        busy = None
        while True:
            self._tx_session_alive = (self._tx_session_alive + 1) & 0xF
            self._send_raw(SESSION_REQUEST_ID, pack_request(self._pairing_key, nonce, self._tx_session_alive), fd=True)
            until = min(deadline, time.perf_counter() + _REQUEST_EVERY)
            with self._cond:
                while self._offer is None:
                    left = until - time.perf_counter()
                    if left <= 0:
                        break
                    self._cond.wait(left)
                offer, self._offer = self._offer, None
            if offer is not None:
                if offer.status == "busy":  # the other host's session may be ending: ask again until the deadline
                    busy = offer
                elif offer.status != "accepted" or offer.version != PROTOCOL_VERSION:
                    raise self._fault(f"can_session: rig {offer.rig_id!r} refused the session: {offer.status} (rig protocol {offer.version}, host protocol {PROTOCOL_VERSION})")
                else:
                    self._accept(offer)
                    return
            if time.perf_counter() >= deadline:
                break
        where = f"{self.interface}:{self.channel}"
        if busy is not None:
            self.counters["session_refused"] += 1
            raise self._fault(f"can_session: rig {busy.rig_id!r} on {where} is paired with another host: refused (busy)")
        why = f" (last rejected: {self._last_reject})" if self._last_reject else ""
        raise self._fault(f"can_no_rig: no SessionResponse within {self.config.start_timeout:g} s on {where} (pairing key {key_id(self._pairing_key)}){why}")

    def _accept(self, offer: SessionOffer) -> None:
        want = self.expect_leg
        if want is not None and not want.matches(offer.leg):
            raise self._fault(f"can_session: rig {offer.rig_id!r} is {offer.leg.describe()}, but the controller models {want.describe()}: refused (start the emulator with --preset {want.preset})")
        self.rig_id = offer.rig_id
        self.rig_leg = offer.leg
        key = session_key(self._pairing_key, self._host_nonce, offer.rig_nonce, offer.rig_id, offer.leg)
        self._secure = SecureChannel(key)
        self.counters["sessions"] += 1

    # -- reader thread -----------------------------------------------------------
    def _on_session_frame(self, fid: int, data: bytes) -> None:
        """A SessionResponse (or a SessionRequest of another host, which only the rig may receive)."""
        spec = self.codec.by_id[fid]
        if len(data) != spec.length:
            self._reject("bad_dlc")
            return
        if frame_crc(fid, memoryview(data)[:-1]) != data[-1]:
            self._reject("bad_checksum")
            return
        nonce = self._host_nonce
        if fid == SESSION_REQUEST_ID or nonce is None or self._secure is not None:
            # another host asking the rig (which refuses it while we hold the session), or the
            # answer to it: counted, not a reject; it cannot touch our session (no key, no nonce)
            self.counters["other_host"] += 1
            return
        kind, offer = parse_response(self._pairing_key, nonce, data)
        if kind is not None:
            self._reject(kind)
            return
        self.counters["valid"] += 1
        with self._cond:
            self._offer = offer
            self._cond.notify_all()

    # -- operator actions --------------------------------------------------------
    def reset_rig(self) -> None:
        """Send the authenticated Reset (HostHeartbeat State 5): the rig clears its latched fault.

        Call it after ``Safety.reset()`` when the same trial goes on (the
        console starts a new trial instead, whose session and Boot re-arm the
        rig).
        """
        self._send_heartbeat("reset")
        # a Fault heartbeat already on its way predates the Reset: ignore Fault states until the rig
        # confirms (a non-Fault heartbeat) or for two heartbeat periods, whichever comes first
        self._reset_grace = 2 * self.config.heartbeat_every + self.config.max_age
        self._reported_fault = False

    # -- diagnostics -------------------------------------------------------------
    def session_info(self) -> dict[str, Any]:
        """The paired rig: id, leg, protocol, pairing key fingerprint, sessions opened."""
        leg: LegIdentity | None = self.rig_leg
        return {
            "protocol": PROTOCOL_VERSION,
            "paired": self._secure is not None,
            "rig_id": self.rig_id,
            "leg": None if leg is None else {"preset": leg.preset, "J": leg.J, "torque_limit": leg.torque_limit, "joints": leg.joints, "digest": leg.digest.hex()},
            "pairing_key": key_id(self._pairing_key),
            "sessions": self.counters["sessions"],
        }

    def rejects_by_kind(self) -> dict[str, dict[str, int]]:
        """Rejected frames by group, per side: ``host`` (what this plant rejected) and ``rig`` (from RigHeartbeat)."""
        rig = self._rig_rejects
        return {"host": group_rejects(self.counters), "rig": {"auth": rig[0], "replay": rig[1], "malformed": rig[2]}}


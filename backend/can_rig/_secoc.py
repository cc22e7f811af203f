"""Secured frames (in the spirit of AUTOSAR SecOC): a freshness value and a truncated MAC per frame.

After the session handshake (:mod:`._session`) every protocol frame but the
two session frames travels as a **CAN FD frame of 20 bytes**::

    bytes 0..7    the authentic PDU: the DBC message (its own AliveCounter and
                  CRC-8 Checksum in its last byte), zero-padded to 8 bytes
    bytes 8..11   FreshnessValue: uint32, little-endian, +1 per frame of that
                  CAN ID and sender, starting at 1 in each session
    bytes 12..19  MAC: the first 8 bytes (64 bits) of keyed BLAKE2s
                  (key = the session key, person = b"mxsecoc2") over
                  ID (uint16 LE) || FreshnessValue (4 bytes) || bytes 0..7

A classic 8-byte frame cannot hold a MAC of useful length beside the
signals (JointState uses all 8 bytes), hence CAN FD.  The whole 32-bit
freshness value is sent, so receivers need no synchronisation: a frame is
accepted when its MAC verifies and its freshness value is larger than the
last accepted one of that ID (``replay`` otherwise).  The MAC is checked
first, so a forged frame cannot move the freshness window.

Cost: one keyed BLAKE2s of 14 bytes, ~0.4 us in CPython (a pre-keyed hasher
copied per frame).
"""

from __future__ import annotations

import hashlib
import hmac

__all__ = ["SECURED_LEN", "PDU_LEN", "MAC_BITS", "FRESHNESS_BITS", "SecureChannel", "AUTH_KINDS"]

SECURED_LEN = 20
"""Length of every secured frame (a valid CAN FD DLC)."""
PDU_LEN = 8
MAC_BITS = 64
FRESHNESS_BITS = 32
_FV_MAX = (1 << FRESHNESS_BITS) - 1

AUTH_KINDS: tuple[str, ...] = (
    "unauthenticated",  # a frame on a secured ID that is not a secured frame (classic, wrong length), or any before the session
    "bad_mac",  # the MAC does not verify: forged, altered, or another session's key
    "replay",  # MAC good, freshness value not newer than the last accepted: a replayed frame
)


class SecureChannel:
    """One session's MAC key and freshness state for both directions of one node.

    Args:
        key: the session key (32 bytes, from :func:`._session.session_key`).

    ``protect`` belongs to the sending thread(s) (callers serialise sends);
    ``verify`` to the one reader thread.
    """

    __slots__ = ("_mac0", "_tx", "_rx")

    def __init__(self, key: bytes) -> None:
        self._mac0 = hashlib.blake2s(key=bytes(key), digest_size=MAC_BITS // 8, person=b"mxsecoc2")
        self._tx: dict[int, int] = {}
        self._rx: dict[int, int] = {}

    def _mac(self, frame_id: int, fv: bytes, pdu: bytes) -> bytes:
        h = self._mac0.copy()
        h.update(frame_id.to_bytes(2, "little") + fv + pdu)
        return h.digest()

    def protect(self, frame_id: int, pdu: bytes | bytearray) -> bytearray:
        """The 20-byte secured frame carrying ``pdu`` (at most 8 bytes) on ``frame_id``."""
        if len(pdu) > PDU_LEN:
            raise ValueError(f"PDU of {len(pdu)} bytes: at most {PDU_LEN}")
        fv = self._tx.get(frame_id, 0) + 1
        if fv > _FV_MAX:
            raise OverflowError("freshness value exhausted: start a new session")
        self._tx[frame_id] = fv
        body = bytes(pdu) + bytes(PDU_LEN - len(pdu))
        fvb = fv.to_bytes(4, "little")
        out = bytearray(body)
        out += fvb
        out += self._mac(frame_id, fvb, body)
        return out

    def verify(self, frame_id: int, data: bytes | bytearray, pdu_len: int) -> tuple[str | None, bytes | None]:
        """``(None, pdu)`` for an authentic, fresh frame, else ``(kind, None)`` with kind in :data:`AUTH_KINDS`."""
        if len(data) != SECURED_LEN:
            return "unauthenticated", None
        body = bytes(data[:PDU_LEN])
        fvb = bytes(data[8:12])
        if not hmac.compare_digest(self._mac(frame_id, fvb, body), bytes(data[12:SECURED_LEN])):
            return "bad_mac", None
        fv = int.from_bytes(fvb, "little")
        if fv <= self._rx.get(frame_id, 0):
            return "replay", None
        self._rx[frame_id] = fv
        return None, body[:pdu_len]

    def last_freshness(self, frame_id: int, *, rx: bool = True) -> int:
        """The last accepted (rx) or sent (tx) freshness value of ``frame_id`` (0: none yet)."""
        return (self._rx if rx else self._tx).get(frame_id, 0)

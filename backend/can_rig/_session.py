"""The paired CAN session: pairing key, leg identity, SessionRequest / SessionResponse, session key.

Handshake (docs/CAN.md, "Session"): both nodes hold a pre-shared 32-byte
**pairing key** K (a key file; the emulator and the console read the same
one).  The host sends ``SessionRequest`` (protocol version, a fresh 128-bit
host nonce Nh, a MAC under K).  The rig answers ``SessionResponse``: its
version, a status (accepted / version mismatch / busy), a fresh rig nonce Nr,
its identity (rig id, the leg preset, a digest of the leg's parameters, J,
the torque limit, the number of joints) and a MAC under K over all of it and
Nh.  Both derive the session key

    Ks = BLAKE2s-256(key = K, person = b"mxsess02", Nh || Nr || rig id || preset || leg digest)

and from then on every other frame is a secured frame under Ks
(:mod:`._secoc`).  The host refuses a rig whose version or leg differs from
what its controller models (``can_session``).  Frames are packed with
``struct`` and described, bit for bit, by ``backend/assets/can/mipexo.dbc``
(a test decodes them with cantools).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from ._codec import frame_crc

__all__ = [
    "PROTOCOL_VERSION",
    "SESSION_REQUEST_ID",
    "SESSION_RESPONSE_ID",
    "SESSION_STATUS",
    "LegIdentity",
    "SessionOffer",
    "default_pairing_key_path",
    "load_pairing_key",
    "key_id",
    "session_key",
    "pack_request",
    "parse_request",
    "pack_response",
    "parse_response",
]

PROTOCOL_VERSION = 2
"""1: the unsecured protocol (CRC-8 + alive counters only); 2: paired session + secured frames."""
SESSION_REQUEST_ID = 0x700
SESSION_RESPONSE_ID = 0x703
REQUEST_LEN = 32
RESPONSE_LEN = 64
SESSION_STATUS = {"accepted": 0, "version_mismatch": 1, "busy": 2}
_STATUS_NAME = {v: k for k, v in SESSION_STATUS.items()}
KEY_BYTES = 32
_REQ = struct.Struct("<BB16s8s")  # version, alive, host nonce, MAC
_RSP = struct.Struct("<BB16s8s8s8sIIB3x8s")  # version, alive|status<<4, rig nonce, rig id, preset, digest, J, tau_max, joints, MAC
_RSP_MAC_AT = 54


def default_pairing_key_path() -> Path:
    """``$MIPEXO_CAN_PAIRING_KEY_FILE`` or ``~/.config/mipexo/can-pairing.key``."""
    env = os.environ.get("MIPEXO_CAN_PAIRING_KEY_FILE")
    return Path(env) if env else Path.home() / ".config" / "mipexo" / "can-pairing.key"


def load_pairing_key(source: bytes | str | Path | None = None, *, create: bool = True) -> bytes:
    """The pre-shared pairing key.

    Args:
        source: the key (``bytes``, at least 16), or a key file (64 hex digits),
            or None for :func:`default_pairing_key_path`.
        create: a missing key *file* is created with 32 random bytes (mode
            0600), so an emulator and a console on one machine pair by default.

    Raises:
        ValueError: a key shorter than 16 bytes, or a file that is not hex.
    """
    if isinstance(source, (bytes, bytearray)):
        if len(source) < 16:
            raise ValueError(f"pairing key of {len(source)} bytes: at least 16 (32 recommended)")
        return bytes(source)
    path = Path(source) if source is not None else default_pairing_key_path()
    if not path.exists() and create:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            pass  # another process created it meanwhile: read theirs
        else:
            with os.fdopen(fd, "w") as f:
                f.write(os.urandom(KEY_BYTES).hex() + "\n")
    text = path.read_text().strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise ValueError(f"pairing key file {path}: must hold hex digits (64 for 32 bytes)") from None
    if len(key) < 16:
        raise ValueError(f"pairing key file {path}: {len(key)} bytes, at least 16 (32 recommended)")
    return key


def key_id(key: bytes) -> str:
    """A short public fingerprint of a key (8 hex digits), to tell keys apart without showing them."""
    return hashlib.blake2s(key, digest_size=4, person=b"mxkeyid").hexdigest()


@dataclass(frozen=True, slots=True)
class LegIdentity:
    """The leg a rig is (or a controller models): what the session compares."""

    preset: str
    """Preset name (at most 8 ASCII characters), e.g. ``rig_like`` or ``paper``."""
    J: float
    """Link inertia about the joint (kg·m²)."""
    torque_limit: float
    """Actuator torque limit (N·m; inf: none)."""
    digest: bytes
    """8-byte BLAKE2s digest of every parameter of the leg (:meth:`from_params`)."""
    joints: int = 1

    @classmethod
    def from_params(cls, preset: str, params: Mapping[str, float], *, joints: int = 1) -> "LegIdentity":
        """Identity from a flat mapping of the leg's parameters (must hold ``J``; ``torque_limit`` optional)."""
        if len(preset.encode("ascii")) > 8:
            raise ValueError(f"preset name {preset!r}: at most 8 ASCII characters")
        canon = json.dumps({k: float(f"{float(v):.9g}") for k, v in sorted(params.items())}, sort_keys=True)
        digest = hashlib.blake2s(canon.encode(), digest_size=8, person=b"mxleg").digest()
        return cls(preset, float(params["J"]), float(params.get("torque_limit", math.inf)), digest, joints)

    def describe(self) -> str:
        lim = "none" if not math.isfinite(self.torque_limit) else f"{self.torque_limit:g} N·m"
        return f"leg preset {self.preset!r} (J = {self.J:.4g} kg·m², torque limit {lim}, {self.joints} joint{'s' if self.joints != 1 else ''}, digest {self.digest.hex()})"

    def matches(self, other: "LegIdentity") -> bool:
        return self.preset == other.preset and self.digest == other.digest and self.joints == other.joints


@dataclass(frozen=True, slots=True)
class SessionOffer:
    """A verified SessionResponse."""

    version: int
    status: str
    rig_nonce: bytes
    rig_id: str
    leg: LegIdentity


def _mac(key: bytes, frame_id: int, *parts: bytes) -> bytes:
    h = hashlib.blake2s(key=key, digest_size=8, person=b"mxpair02")
    h.update(frame_id.to_bytes(2, "little"))
    for p in parts:
        h.update(p)
    return h.digest()


def _ascii8(text: str) -> bytes:
    raw = text.encode("ascii")
    if len(raw) > 8:
        raise ValueError(f"{text!r}: at most 8 ASCII characters")
    return raw.ljust(8, b"\0")


def _finish(frame_id: int, data: bytearray) -> bytearray:
    data[-1] = frame_crc(frame_id, memoryview(data)[:-1])
    return data


def _crc_ok(frame_id: int, data: bytes | bytearray, length: int) -> str | None:
    if len(data) != length:
        return "bad_dlc"
    if frame_crc(frame_id, memoryview(data)[:-1]) != data[-1]:
        return "bad_checksum"
    return None


def session_key(pairing_key: bytes, host_nonce: bytes, rig_nonce: bytes, rig_id: str, leg: LegIdentity) -> bytes:
    """Ks, the per-session MAC key (both nodes derive it; it never travels)."""
    h = hashlib.blake2s(key=pairing_key, digest_size=32, person=b"mxsess02")
    h.update(host_nonce + rig_nonce + _ascii8(rig_id) + _ascii8(leg.preset) + leg.digest)
    return h.digest()


def pack_request(pairing_key: bytes, host_nonce: bytes, alive: int, *, version: int = PROTOCOL_VERSION) -> bytearray:
    """SessionRequest (32 bytes, CAN FD)."""
    head = struct.pack("<BB16s", version, alive & 0xF, host_nonce)
    data = bytearray(REQUEST_LEN)
    _REQ.pack_into(data, 0, version, alive & 0xF, host_nonce, _mac(pairing_key, SESSION_REQUEST_ID, head))
    return _finish(SESSION_REQUEST_ID, data)


def parse_request(pairing_key: bytes, data: bytes | bytearray) -> tuple[str | None, int, bytes]:
    """``(kind, version, host nonce)``: kind None for a request under this pairing key, else ``bad_dlc``/``bad_checksum``/``bad_mac``."""
    kind = _crc_ok(SESSION_REQUEST_ID, data, REQUEST_LEN)
    if kind is not None:
        return kind, -1, b""
    version, _alive, nonce, mac = _REQ.unpack_from(bytes(data), 0)
    if not hmac.compare_digest(mac, _mac(pairing_key, SESSION_REQUEST_ID, bytes(data[:18]))):
        return "bad_mac", version, nonce
    return None, version, nonce


def pack_response(pairing_key: bytes, host_nonce: bytes, rig_nonce: bytes, *, status: str, rig_id: str, leg: LegIdentity, alive: int, version: int = PROTOCOL_VERSION) -> bytearray:
    """SessionResponse (64 bytes, CAN FD), bound to ``host_nonce`` by its MAC."""
    j = round(leg.J * 1e6)
    lim = 0 if not math.isfinite(leg.torque_limit) else round(leg.torque_limit * 1e3)
    if not (0 <= j <= 0xFFFFFFFF and 0 <= lim <= 0xFFFFFFFF):
        raise ValueError(f"leg J = {leg.J} or torque limit = {leg.torque_limit} outside the SessionResponse range")
    data = bytearray(RESPONSE_LEN)
    _RSP.pack_into(data, 0, version, (alive & 0xF) | (SESSION_STATUS[status] << 4), rig_nonce, _ascii8(rig_id), _ascii8(leg.preset), leg.digest, j, lim, leg.joints, bytes(8))
    data[_RSP_MAC_AT : _RSP_MAC_AT + 8] = _mac(pairing_key, SESSION_RESPONSE_ID, host_nonce, bytes(data[:_RSP_MAC_AT]))
    return _finish(SESSION_RESPONSE_ID, data)


def parse_response(pairing_key: bytes, host_nonce: bytes, data: bytes | bytearray) -> tuple[str | None, SessionOffer | None]:
    """``(None, offer)`` for a response to *our* request under this pairing key, else ``(kind, None)``."""
    kind = _crc_ok(SESSION_RESPONSE_ID, data, RESPONSE_LEN)
    if kind is not None:
        return kind, None
    raw = bytes(data)
    if not hmac.compare_digest(raw[_RSP_MAC_AT : _RSP_MAC_AT + 8], _mac(pairing_key, SESSION_RESPONSE_ID, host_nonce, raw[:_RSP_MAC_AT])):
        return "bad_mac", None
    version, al_st, nonce, rig_id, preset, digest, j, lim, joints, _ = _RSP.unpack_from(raw, 0)
    status = _STATUS_NAME.get(al_st >> 4, f"status {al_st >> 4}")
    leg = LegIdentity(preset.rstrip(b"\0").decode("ascii", "replace"), j * 1e-6, lim * 1e-3 if lim else math.inf, digest, joints)
    return None, SessionOffer(version, status, nonce, rig_id.rstrip(b"\0").decode("ascii", "replace"), leg)

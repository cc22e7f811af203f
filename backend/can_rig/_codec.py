"""The mipexo CAN protocol: DBC loading, CRC-8 + alive counters, frame checks.

Pure functions and small classes, no threads and no bus: the same code runs on
the host (:class:`~backend.can_rig.CanPlant`) and in the rig emulator.

Every frame of ``backend/assets/can/mipexo.dbc`` carries

* ``AliveCounter`` (4 bits): +1 per frame of that ID, mod 16;
* ``Checksum`` (its last byte): CRC-8 SAE J1850 (poly 0x1D, init 0xFF,
  xor-out 0xFF) over the frame ID (low byte, high byte) followed by every data
  byte but the last, so a frame copied onto another ID fails too (the
  AUTOSAR E2E profile-1 idea of a data ID).

A signed signal's raw minimum (``-2**(n-1)``) is SNA, "signal not available":
it decodes to NaN.  Bits are packed and unpacked by cantools; scaling, range
and SNA handling are done here so that a bad value is counted, never raised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import cantools

__all__ = [
    "crc8",
    "frame_crc",
    "default_dbc_path",
    "load_dbc",
    "Codec",
    "CodecError",
    "MessageSpec",
    "SignalSpec",
    "AliveCheck",
    "REJECT_KINDS",
    "FOREIGN_KINDS",
]

# -- CRC-8 SAE J1850 -----------------------------------------------------------


def _crc_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


_CRC_TABLE = _crc_table(0x1D)


def crc8(data: Iterable[int], init: int = 0xFF, xor_out: int = 0xFF) -> int:
    """CRC-8 SAE J1850 of ``data`` (check value of b"123456789" is 0x4B)."""
    t = _CRC_TABLE
    c = init
    for b in data:
        c = t[c ^ b]
    return c ^ xor_out


def frame_crc(frame_id: int, payload: bytes | bytearray | memoryview) -> int:
    """The Checksum byte of a frame: CRC-8 over the ID (2 bytes, LE) and ``payload`` (all bytes but the last)."""
    t = _CRC_TABLE
    c = t[0xFF ^ (frame_id & 0xFF)]
    c = t[c ^ ((frame_id >> 8) & 0xFF)]
    for b in payload:
        c = t[c ^ b]
    return c ^ 0xFF


# -- the DBC ---------------------------------------------------------------------


def default_dbc_path() -> Path:
    """The packaged DBC, ``backend/assets/can/mipexo.dbc`` (importlib.resources: a checkout or a wheel)."""
    from ..assets import asset_path

    return asset_path("can", "mipexo.dbc")


def load_dbc(path: str | Path | None = None) -> cantools.database.can.Database:
    """Load (and strictly check) the DBC; ``None`` loads :func:`default_dbc_path`."""
    return cantools.database.load_file(str(path if path is not None else default_dbc_path()), strict=True)


# Rejections: a frame on one of the protocol's IDs (or a bus error frame) that
# was not accepted.  They count toward CanConfig.reject_limit.
REJECT_KINDS: tuple[str, ...] = (
    "bad_dlc",  # length differs from the DBC
    "bad_checksum",  # CRC-8 mismatch
    "sna",  # a required signal is "not available" (NaN)
    "out_of_range",  # a signal outside its DBC [min|max]
    "repeated_counter",  # AliveCounter did not advance (frozen sender, duplicated frame)
    "counter_jump",  # AliveCounter jumped by more than max_counter_delta
    "stale",  # JointState.CmdEcho says the state answers a command older than max_age periods
    "unexpected_id",  # a frame only this node may send (a second master on the bus)
    "error_frame",  # a CAN error frame
    "remote_frame",  # an RTR frame (the protocol uses none)
    "unauthenticated",  # protocol 2: not a secured frame on a secured ID (classic / wrong length / before the session)
    "bad_mac",  # protocol 2: the SecOC MAC does not verify (forged, altered, another session's key)
    "replay",  # protocol 2: MAC good, freshness value not newer than the last accepted
)
# Frames that are not ours at all: counted, never a fault by themselves (a shared bus has other nodes).
FOREIGN_KINDS: tuple[str, ...] = ("unknown_id",)


class CodecError(ValueError):
    """A value cannot be encoded (out of the DBC range and no SNA for it)."""


@dataclass(frozen=True, slots=True)
class SignalSpec:
    name: str
    scale: float
    offset: float
    minimum: float
    maximum: float
    sna: int | None
    """Raw SNA value (signed signals only), else None."""
    raw_min: int
    raw_max: int
    optional: bool
    """SNA is allowed (decodes to NaN) instead of rejecting the frame."""


@dataclass(frozen=True, slots=True)
class MessageSpec:
    name: str
    frame_id: int
    length: int
    senders: tuple[str, ...]
    cycle_time_ms: int | None
    signals: tuple[SignalSpec, ...]
    """Value signals (not AliveCounter or Checksum)."""
    message: cantools.database.can.Message


# Signals whose SNA is a legal value: the rig may lack that sensor.
OPTIONAL_SIGNALS = frozenset({("JointState", "InteractionTorque"), ("PilotState", "ShankAngle")})


def _attr(message, name: str, default):
    attrs = message.dbc.attributes if message.dbc is not None else {}
    return attrs[name].value if name in attrs else default


class Codec:
    """Encode and check the frames of one node (``"HOST"`` or ``"RIG"``).

    Args:
        db: the loaded DBC (default: :func:`load_dbc`).
        node: which node this codec serves; frames only this node sends are
            ``unexpected_id`` when received.
    """

    def __init__(self, db: cantools.database.can.Database | None = None, *, node: str = "HOST") -> None:
        self.db = db if db is not None else load_dbc()
        if node not in {n.name for n in self.db.nodes}:
            raise CodecError(f"node = {node!r} is not in the DBC: must be one of {[n.name for n in self.db.nodes]}")
        self.node = node
        self.by_name: dict[str, MessageSpec] = {}
        self.by_id: dict[int, MessageSpec] = {}
        for m in self.db.messages:
            spec = self._spec(m)
            self.by_name[m.name] = spec
            self.by_id[m.frame_id] = spec
        # IDs this node must never receive from someone else
        self.own_only = frozenset(s.frame_id for s in self.by_id.values() if s.senders == (node,))
        # protocol 2: IDs that travel as secured frames (DBC attribute SecOC_Protected, default 1)
        self.secured = frozenset(m.frame_id for m in self.db.messages if _attr(m, "SecOC_Protected", 1))

    @staticmethod
    def _spec(m) -> MessageSpec:
        names = [s.name for s in m.signals]
        for need in ("AliveCounter", "Checksum"):
            if need not in names:
                raise CodecError(f"DBC message {m.name} lacks the {need} signal")
        ck = m.get_signal_by_name("Checksum")
        if not (ck.length == 8 and ck.start == 8 * (m.length - 1) and ck.byte_order == "little_endian"):
            raise CodecError(f"DBC message {m.name}: Checksum must be the last byte")
        ac = m.get_signal_by_name("AliveCounter")
        if ac.length != 4 or ac.is_signed:
            raise CodecError(f"DBC message {m.name}: AliveCounter must be 4 unsigned bits")
        sigs = []
        for s in m.signals:
            if s.name in ("AliveCounter", "Checksum"):
                continue
            if s.is_signed:
                raw_min, raw_max = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
                sna = raw_min
            else:
                raw_min, raw_max, sna = 0, (1 << s.length) - 1, None
            lo = s.minimum if s.minimum is not None else raw_min * s.scale + s.offset
            hi = s.maximum if s.maximum is not None else raw_max * s.scale + s.offset
            sigs.append(
                SignalSpec(s.name, float(s.scale), float(s.offset), float(lo), float(hi), sna, raw_min, raw_max, (m.name, s.name) in OPTIONAL_SIGNALS)
            )
        return MessageSpec(m.name, m.frame_id, m.length, tuple(m.senders), m.cycle_time, tuple(sigs), m)

    # -- encode ----------------------------------------------------------------
    def encode(self, name: str, values: dict, alive: int, *, sna_if_invalid: bool = False) -> bytearray:
        """The payload of ``name`` with ``values`` (physical units), the counter and its CRC.

        Missing signals encode as 0.  A NaN or out-of-range value raises
        :class:`CodecError`, or with ``sna_if_invalid`` encodes SNA (a rig
        reporting a reading it cannot represent).
        """
        spec = self.by_name[name]
        raw: dict[str, int] = {"AliveCounter": alive & 0xF, "Checksum": 0}
        for s in spec.signals:
            v = values.get(s.name, 0)
            v = float(v)
            if not (s.minimum <= v <= s.maximum):  # also catches NaN
                if sna_if_invalid and s.sna is not None:
                    raw[s.name] = s.sna
                    continue
                raise CodecError(f"{name}.{s.name} = {v!r} is outside [{s.minimum:g}, {s.maximum:g}]")
            r = round((v - s.offset) / s.scale)
            raw[s.name] = min(max(r, s.raw_min + (1 if s.sna is not None else 0)), s.raw_max)
        data = bytearray(spec.message.encode(raw, scaling=False, strict=False))
        data[-1] = frame_crc(spec.frame_id, memoryview(data)[:-1])
        return data

    # -- check + decode --------------------------------------------------------
    def check(
        self,
        frame_id: int,
        data: bytes | bytearray,
        *,
        is_extended: bool = False,
        is_error: bool = False,
        is_remote: bool = False,
    ) -> tuple[str | None, MessageSpec | None, dict | None, int]:
        """Classify one received frame.

        Returns:
            ``(kind, spec, values, alive)``: ``kind`` is None for a well-formed
            frame (``values`` in physical units, NaN for an optional SNA) or one
            of :data:`REJECT_KINDS` / :data:`FOREIGN_KINDS`.  Counter checks are
            the caller's (:class:`AliveCheck`): they need per-sender state.
        """
        if is_error:
            return "error_frame", None, None, -1
        spec = None if is_extended else self.by_id.get(frame_id)
        if spec is None:
            return "unknown_id", None, None, -1
        if is_remote:
            return "remote_frame", spec, None, -1
        if frame_id in self.own_only:
            return "unexpected_id", spec, None, -1
        if len(data) != spec.length:
            return "bad_dlc", spec, None, -1
        if frame_crc(frame_id, memoryview(data)[:-1]) != data[-1]:
            return "bad_checksum", spec, None, -1
        raw = spec.message.decode(bytes(data), decode_choices=False, scaling=False)
        values: dict[str, float] = {}
        for s in spec.signals:
            r = raw[s.name]
            if r == s.sna:
                if not s.optional:
                    return "sna", spec, None, -1
                values[s.name] = math.nan
                continue
            v = r * s.scale + s.offset
            # a half-LSB tolerance: the DBC limits are rounded decimals of the raw grid
            if v < s.minimum - 0.5 * s.scale or v > s.maximum + 0.5 * s.scale:
                return "out_of_range", spec, None, -1
            values[s.name] = v
        return None, spec, values, int(raw["AliveCounter"])


class AliveCheck:
    """Alive-counter policy per message (the AUTOSAR E2E state machine, reduced).

    delta = (counter - last) mod 16:  0 -> ``repeated_counter`` (rejected);
    1 .. max_delta -> accepted, ``delta - 1`` frames lost;  larger ->
    ``counter_jump`` (rejected) and re-synchronised, so the next consecutive
    frame is accepted again.  After :meth:`reset` the first frame is accepted.
    """

    __slots__ = ("max_delta", "_last")

    def __init__(self, max_delta: int = 2) -> None:
        self.max_delta = max_delta
        self._last: dict[int, int] = {}

    def reset(self) -> None:
        self._last.clear()

    def check(self, frame_id: int, counter: int) -> tuple[str | None, int]:
        """(kind or None, frames lost)."""
        last = self._last.get(frame_id)
        self._last[frame_id] = counter
        if last is None:
            return None, 0
        delta = (counter - last) & 0xF
        if delta == 0:
            return "repeated_counter", 0
        if delta > self.max_delta:
            return "counter_jump", 0
        return None, delta - 1

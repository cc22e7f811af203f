"""The CAN-connected rig: protocol codec, CanPlant, CAN logging.

Public names only; the work lives in ``_codec``, ``_plant`` and ``_log``.
See docs/CAN.md for the protocol (assets/can/mipexo.dbc) and the fault policy.
"""

from ._codec import (
    FOREIGN_KINDS,
    REJECT_KINDS,
    AliveCheck,
    Codec,
    CodecError,
    crc8,
    default_dbc_path,
    frame_crc,
    load_dbc,
)
from ._log import CanLog
from ._plant import FAULT_PREFIXES, HOST_STATE, CanConfig, CanFault, CanPlant
from ._reader import BusReader

__all__ = [
    "CanPlant",
    "CanConfig",
    "CanFault",
    "CanLog",
    "BusReader",
    "Codec",
    "CodecError",
    "AliveCheck",
    "crc8",
    "frame_crc",
    "default_dbc_path",
    "load_dbc",
    "REJECT_KINDS",
    "FOREIGN_KINDS",
    "FAULT_PREFIXES",
    "HOST_STATE",
]

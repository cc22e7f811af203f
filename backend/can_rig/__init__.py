"""The CAN-connected rig: protocol codec, CanPlant, CAN logging.

Public names only; the work lives in ``_codec``, ``_session`` (pairing), ``_secoc`` (secured frames), ``_plant`` and ``_log``.
See docs/CAN.md for the protocol (backend/assets/can/mipexo.dbc) and the fault policy.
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
from ._faults import REJECT_GROUPS, RIG_FAULT, group_rejects
from ._log import CanLog
from ._plant import FAULT_PREFIXES, HOST_STATE, CanConfig, CanFault, CanPlant
from ._reader import BusReader
from ._secoc import AUTH_KINDS, MAC_BITS, SECURED_LEN, SecureChannel
from ._session import (
    PROTOCOL_VERSION,
    SESSION_REQUEST_ID,
    SESSION_RESPONSE_ID,
    LegIdentity,
    default_pairing_key_path,
    key_id,
    load_pairing_key,
)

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
    "RIG_FAULT",
    "REJECT_GROUPS",
    "group_rejects",
    "SecureChannel",
    "SECURED_LEN",
    "MAC_BITS",
    "AUTH_KINDS",
    "PROTOCOL_VERSION",
    "SESSION_REQUEST_ID",
    "SESSION_RESPONSE_ID",
    "LegIdentity",
    "load_pairing_key",
    "default_pairing_key_path",
    "key_id",
]

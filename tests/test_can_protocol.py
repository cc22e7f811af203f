"""The DBC and the codec: loading, CRC-8, alive counters, encode/decode at the signal limits, rejections."""

from __future__ import annotations

import math
import random
import subprocess
import sys

import can
import pytest

from backend.can_rig import FOREIGN_KINDS, REJECT_KINDS, AliveCheck, Codec, CodecError, crc8, default_dbc_path, frame_crc, load_dbc

REQUIRED = {
    "JointState": {"Angle", "Velocity", "Status", "AliveCounter", "Checksum"},
    "PilotState": {"ThighAngle", "ShankAngle", "AliveCounter", "Checksum"},
    "GaitEvent": {"HeelStrike_L", "ToeOff_L", "HeelStrike_R", "ToeOff_R", "AliveCounter", "Checksum"},
    "TorqueCommand": {"Torque_J0", "Enable", "AliveCounter", "Checksum"},
    "HostHeartbeat": {"State", "AliveCounter", "Checksum"},
    "RigHeartbeat": {"State", "AliveCounter", "Checksum"},
    "EStop": {"EStopActive", "AliveCounter", "Checksum"},
}


@pytest.fixture(scope="module")
def db():
    return load_dbc()


@pytest.fixture(scope="module")
def host(db):
    return Codec(db, node="HOST")


@pytest.fixture(scope="module")
def rig(db):
    return Codec(db, node="RIG")


def test_dbc_loads_with_every_message_and_units(db):
    assert default_dbc_path().name == "mipexo.dbc"
    names = {m.name for m in db.messages}
    assert set(REQUIRED) <= names
    for name, sigs in REQUIRED.items():
        m = db.get_message_by_name(name)
        assert sigs <= {s.name for s in m.signals}, name
        assert m.frame_id < 0x800 and not m.is_extended_frame
    assert db.get_message_by_name("JointState").get_signal_by_name("Angle").unit == "rad"
    assert db.get_message_by_name("TorqueCommand").get_signal_by_name("Torque_J0").unit == "N.m"
    assert db.get_message_by_name("EStop").frame_id < db.get_message_by_name("TorqueCommand").frame_id < db.get_message_by_name("JointState").frame_id
    assert db.get_message_by_name("TorqueCommand").cycle_time == 1


def test_crc8_sae_j1850_check_value():
    assert crc8(b"123456789") == 0x4B
    assert crc8(b"") == 0x00
    # the frame CRC covers the ID: the same payload on another ID differs
    assert frame_crc(0x100, b"\x01\x02") != frame_crc(0x101, b"\x01\x02")
    assert frame_crc(0x100, b"\x01\x02") == crc8(bytes([0x00, 0x01, 0x01, 0x02]))


def _limit_cases(spec):
    """Per signal: minimum, maximum, zero-ish middle (and NaN for SNA-capable optional signals)."""
    lo = {s.name: s.minimum for s in spec.signals}
    hi = {s.name: s.maximum for s in spec.signals}
    mid = {s.name: (0.0 if s.minimum <= 0.0 <= s.maximum else s.minimum) for s in spec.signals}
    return [("min", lo), ("max", hi), ("mid", mid)]


@pytest.mark.parametrize("name", sorted(REQUIRED))
@pytest.mark.parametrize("alive", [0, 7, 15])
def test_every_message_round_trips_at_its_signal_limits(host, rig, name, alive):
    spec = host.by_name[name]
    sender = host if "HOST" in spec.senders else rig
    receiver = rig if sender is host else host
    for label, values in _limit_cases(spec):
        data = sender.encode(name, values, alive)
        assert len(data) == spec.length
        kind, got_spec, got, got_alive = receiver.check(spec.frame_id, data)
        assert kind is None, (name, label, kind)
        assert got_spec.name == name and got_alive == alive
        for s in spec.signals:
            assert got[s.name] == pytest.approx(values[s.name], abs=0.5 * s.scale + 1e-12), (name, label, s.name)


def test_optional_signals_carry_nan_as_sna_required_ones_reject(host, rig):
    d = rig.encode("JointState", {"Angle": 0.1, "Velocity": 0.0, "InteractionTorque": math.nan}, 1, sna_if_invalid=True)
    kind, _, v, _ = host.check(0x100, d)
    assert kind is None and math.isnan(v["InteractionTorque"])
    d = rig.encode("JointState", {"Angle": math.nan, "Velocity": 0.0}, 1, sna_if_invalid=True)
    assert host.check(0x100, d)[0] == "sna"
    d = rig.encode("JointState", {"Angle": 4.0, "Velocity": 0.0}, 1, sna_if_invalid=True)  # beyond the DBC range: SNA
    assert host.check(0x100, d)[0] == "sna"


@pytest.mark.parametrize("value", [300.01, -301.0, math.nan, math.inf])
def test_encode_refuses_out_of_range_and_nonfinite(host, value):
    with pytest.raises(CodecError, match="Torque_J0"):
        host.encode("TorqueCommand", {"Torque_J0": value, "Enable": 1}, 0)


def test_out_of_range_raw_value_with_a_valid_crc_is_rejected(host, db):
    m = db.get_message_by_name("JointState")
    raw = {"Angle": 32000, "Velocity": 0, "InteractionTorque": 0, "Status": 0, "AliveCounter": 1, "Checksum": 0}  # 3.2 rad > pi
    data = bytearray(m.encode(raw, scaling=False, strict=False))
    data[-1] = frame_crc(m.frame_id, data[:-1])
    assert host.check(m.frame_id, data)[0] == "out_of_range"


def test_codec_classifies_every_malformed_kind(host, rig):
    good = rig.encode("JointState", {"Angle": 0.2, "Velocity": 1.0}, 3)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x01
    cases = [
        (dict(frame_id=0x100, data=good), None),
        (dict(frame_id=0x100, data=good[:-1]), "bad_dlc"),
        (dict(frame_id=0x100, data=good + b"\x00"), "bad_dlc"),
        (dict(frame_id=0x100, data=bad_crc), "bad_checksum"),
        (dict(frame_id=0x101, data=good), "bad_checksum"),  # a JointState copied onto the PilotState ID
        (dict(frame_id=0x123, data=good), "unknown_id"),
        (dict(frame_id=0x100, data=good, is_extended=True), "unknown_id"),
        (dict(frame_id=0x100, data=good, is_error=True), "error_frame"),
        (dict(frame_id=0x100, data=b"", is_remote=True), "remote_frame"),
        (dict(frame_id=0x080, data=host.encode("TorqueCommand", {}, 1)), "unexpected_id"),  # another host
    ]
    for kw, want in cases:
        assert host.check(**kw)[0] == want, kw
    assert set(REJECT_KINDS).isdisjoint(FOREIGN_KINDS)


@pytest.mark.parametrize(
    "sequence, kinds",
    [
        ([0, 1, 2, 3], [None, None, None, None]),
        ([5, 5], [None, "repeated_counter"]),
        ([14, 15, 0, 1], [None, None, None, None]),  # wrap-around
        ([0, 2], [None, None]),  # one frame lost: accepted (max_delta 2)
        ([0, 3, 4], [None, "counter_jump", None]),  # jump rejected, then re-synchronised
    ],
)
def test_alive_counter_policy(sequence, kinds):
    a = AliveCheck(max_delta=2)
    assert [a.check(0x100, c)[0] for c in sequence] == kinds


def test_alive_counter_counts_lost_frames():
    a = AliveCheck(max_delta=3)
    a.check(1, 0)
    assert a.check(1, 3) == (None, 2)


def test_100k_random_frames_never_raise_and_land_in_a_known_kind(host, rig):
    """Random IDs, lengths and payloads straight into the codec: nothing raises, every frame is classified."""
    rng = random.Random(1)
    ids = list(host.by_id) + [rng.randrange(0x800) for _ in range(20)]
    kinds: dict[str | None, int] = {}
    for _ in range(100_000):
        fid = rng.choice(ids)
        data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))
        kind = host.check(fid, data)[0]
        kinds[kind] = kinds.get(kind, 0) + 1
    assert sum(kinds.values()) == 100_000
    assert set(kinds) <= set(REJECT_KINDS) | set(FOREIGN_KINDS) | {None}
    # random payloads pass CRC-8 + length by chance at about 1/256 of the right-length frames
    assert kinds.get(None, 0) < 100_000 / len(ids) * (1 / 9) * 0.02 * len(host.by_id)


def test_backend_can_rig_imports_no_sim_console_or_ui():
    code = "import sys, backend.can_rig; bad=[m for m in sys.modules if m.split('.')[0] in ('sim','console','viser','rerun','fastapi','uvicorn')]; print(bad); sys.exit(1 if bad else 0)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_python_can_message_objects_flow_through(host, rig):
    msg = can.Message(arbitration_id=0x100, data=rig.encode("JointState", {"Angle": -0.5}, 9), is_extended_id=False)
    kind, spec, v, alive = host.check(msg.arbitration_id, msg.data, is_extended=msg.is_extended_id)
    assert kind is None and spec.name == "JointState" and alive == 9 and v["Angle"] == pytest.approx(-0.5)

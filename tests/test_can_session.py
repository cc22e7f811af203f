"""Protocol 2 on python-can's in-process ``virtual`` bus: the paired session and the secured frames.

A third node that sniffs the bus (counters, freshness values, whole frames)
cannot change the console's state nor drive the rig; replays are rejected on
both sides; a second host is refused; a trickle of malformed frames at 1 per
ms latches a named fault; the console refuses an emulator of another leg; an
authenticated reset, and only that, re-arms the rig.
"""

from __future__ import annotations

import time
import uuid

import can
import cantools
import pytest

from backend.can_rig import RIG_FAULT, CanPlant, Codec, LegIdentity, frame_crc, load_dbc
from backend.can_rig._session import pack_request, pack_response
from backend.plant import PlantFault
from backend.types import ZERO_COMMAND, Command
from sim.pilots import make_pilot
from sim.plant import SimPlant
from sim.rig_emulator import RigEmulator, leg_identity
from sim.rig_like import preset

KEY = bytes(range(32))


@pytest.fixture
def channel():
    return f"sess-{uuid.uuid4().hex[:8]}"


def _pair(channel, *, emu_opts=None, **plant_opts):
    emu = RigEmulator(SimPlant(make_pilot("sine")), channel=channel, pairing_key=KEY, **(emu_opts or {})).start()
    plant = CanPlant(channel=channel, pairing_key=KEY, rx_wait=0.1, **plant_opts)
    plant.start()
    return emu, plant


def _ticks(plant, n, tau=1.0, t0=0.0):
    faults = []
    for k in range(n):
        try:
            plant.read(t0 + k * plant.dt, plant.dt)
        except PlantFault as exc:
            faults.append(exc.name)
        plant.write(Command(tau=tau))
    return faults


def _sniffer(channel):
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


def _drain(bus, t=0.05):
    out = []
    while (m := bus.recv(t)) is not None:
        out.append(m)
    return out


def test_a_third_node_with_sniffed_counters_cannot_move_the_console_or_drive_the_rig(channel):
    emu, plant = _pair(channel)
    node = _sniffer(channel)
    try:
        assert _ticks(plant, 50) == []
        seen = _drain(node)
        codec = Codec(node="RIG")
        js = [m for m in seen if m.arbitration_id == 0x100][-1]
        cmd = [m for m in seen if m.arbitration_id == 0x80][-1]
        theta_before = plant.read(0.05, plant.dt).theta
        # forged JointState: the sniffed alive counter + 1, a valid CRC-8, the sniffed freshness + 1, a guessed MAC
        alive = codec.check(0x100, js.data[:8])[3]
        fake = codec.encode("JointState", {"Angle": 1.9876, "Velocity": 0.0, "InteractionTorque": 0.0, "Status": 0}, alive + 1)
        fv = int.from_bytes(js.data[8:12], "little") + 1
        forged_js = bytes(fake) + fv.to_bytes(4, "little") + bytes(8)
        # forged TorqueCommand: 20 N·m, Enable 1, counters continued from the sniffed command
        c_alive = cmd.data[6] & 0xF  # TorqueCommand.AliveCounter: bits 48-51
        fake_cmd = Codec(node="HOST").encode("TorqueCommand", {"Torque_J0": 20.0, "Enable": 1}, c_alive + 1)
        c_fv = int.from_bytes(cmd.data[8:12], "little") + 1
        forged_cmd = bytes(fake_cmd) + c_fv.to_bytes(4, "little") + bytes(range(8))
        for _ in range(30):
            node.send(can.Message(arbitration_id=0x100, data=forged_js, is_extended_id=False, is_fd=True))
            node.send(can.Message(arbitration_id=0x80, data=forged_cmd, is_extended_id=False, is_fd=True))
            node.send(can.Message(arbitration_id=0x80, data=bytes(fake_cmd), is_extended_id=False))  # classic: unauthenticated
        time.sleep(0.1)
        faults = _ticks(plant, 25, tau=1.0, t0=0.1)
        # the console: every forged frame rejected, the angle never taken, a named fault latched
        assert plant.counters["bad_mac"] >= 30
        assert abs(plant._js.angle - 1.9876) > 0.5 and abs(theta_before - 1.9876) > 0.5  # the newest accepted state is the rig's
        assert faults and faults[0] in ("can_integrity", "can_reject_rate")
        # the rig: no forged command ever applied, its drive latched off by the rejected host frames
        assert max(abs(t) for t in emu.history.tau) < 5.0
        assert emu.counters["rej_auth"] >= 60
        assert emu._rig_fault == RIG_FAULT["integrity"]
        assert not emu.history.enable[-1]
        groups = plant.rejects_by_kind()
        assert groups["host"]["auth"] >= 30 and groups["rig"]["auth"] >= 60  # both sides, in the status
    finally:
        node.shutdown()
        plant.stop()
        emu.stop()


def test_replayed_frames_are_rejected_on_both_sides(channel):
    emu, plant = _pair(channel)
    node = _sniffer(channel)
    try:
        _ticks(plant, 40)
        seen = _drain(node)
        steps = emu.step
        for m in seen:  # the whole recorded traffic, sent again
            node.send(can.Message(arbitration_id=m.arbitration_id, data=m.data, is_extended_id=False, is_fd=m.is_fd))
        time.sleep(0.1)
        assert emu.step == steps  # not one replayed command stepped the rig
        assert emu.counters["rej_replay"] >= 40
        assert plant.counters["replay"] >= 40
    finally:
        node.shutdown()
        plant.stop()
        emu.stop()


def test_a_second_host_is_refused_and_reported(channel):
    emu, first = _pair(channel)
    try:
        second = CanPlant(channel=channel, pairing_key=KEY, rx_wait=0.1, start_timeout=0.3)
        with pytest.raises(PlantFault, match="paired with another host") as info:
            _ticks(first, 5)
            second.start()
        assert info.value.name == "can_session"
        assert emu.counters["refused_hosts"] >= 1 and any("refused" in e for e in emu.events)
        assert _ticks(first, 50) == []  # the first host keeps the rig
        assert first.counters["other_host"] >= 2  # and saw the other host's session frames (counted, not a fault)
        second.stop()
    finally:
        first.stop()
        emu.stop()


def test_a_wrong_pairing_key_gets_no_session(channel):
    emu = RigEmulator(SimPlant(), channel=channel, pairing_key=KEY).start()
    try:
        plant = CanPlant(channel=channel, pairing_key=bytes(32), start_timeout=0.3)
        with pytest.raises(PlantFault, match="can_no_rig"):
            plant.start()
        assert emu.counters["rej_auth"] >= 1 and emu.counters["sessions"] == 0
        plant.stop()
    finally:
        emu.stop()


def test_malformed_frames_at_one_per_ms_latch_a_named_fault(channel):
    emu, plant = _pair(channel)
    node = _sniffer(channel)
    try:
        assert _ticks(plant, 20) == []
        faults = []
        for k in range(200):
            # 1 malformed frame per period: never 10 within the 5-period window of can_integrity
            node.send(can.Message(arbitration_id=0x100, data=bytes(20), is_extended_id=False, is_fd=True))
            faults += _ticks(plant, 1, t0=0.02 + k * plant.dt)
        assert "can_integrity" not in faults
        assert faults and faults[0] == "can_reject_rate"
        assert plant.last_fault.startswith("can_reject_rate: 25 frames rejected within 100 periods")
    finally:
        node.shutdown()
        plant.stop()
        emu.stop()


def test_the_console_refuses_an_emulator_of_another_leg(channel):
    emu = RigEmulator(SimPlant(make_pilot("sine"), *preset("paper")), channel=channel, pairing_key=KEY).start()
    try:
        want = leg_identity(*preset("rig_like"))
        plant = CanPlant(channel=channel, pairing_key=KEY, expect_leg=want)
        with pytest.raises(PlantFault) as info:
            plant.start()
        assert info.value.name == "can_session"
        assert "'paper'" in info.value.reason and "'rig_like'" in info.value.reason and "0.02193" in info.value.reason and "0.457" in info.value.reason
        plant.stop()
        ok = CanPlant(channel=channel, pairing_key=KEY, expect_leg=leg_identity(*preset("paper")), rx_wait=0.1)
        ok.start()  # the matched leg pairs
        assert ok.session_info()["leg"]["preset"] == "paper"
        ok.stop()
    finally:
        emu.stop()


def test_only_an_authenticated_reset_rearms_the_rig(channel):
    emu, plant = _pair(channel)
    node = _sniffer(channel)
    try:
        _ticks(plant, 20)
        plant.write(ZERO_COMMAND)  # what the engine writes while a fault is latched: a Fault heartbeat
        time.sleep(0.05)
        assert emu._rig_fault == RIG_FAULT["host_fault"]
        # a third node's Reset (no key) does nothing but count
        hb = Codec(node="HOST").encode("HostHeartbeat", {"State": 5}, 7)
        node.send(can.Message(arbitration_id=0x701, data=bytes(hb) + bytes(17), is_extended_id=False, is_fd=True))
        time.sleep(0.05)
        assert emu._rig_fault == RIG_FAULT["host_fault"] and emu.counters["resets"] == 0
        _ticks(plant, 5, t0=0.1)
        assert not emu.history.enable[-1]  # enabled commands, but the rig stays disabled
        plant.reset_rig()
        _ticks(plant, 20, t0=0.2)
        assert emu._rig_fault == 0 and emu.counters["resets"] == 1
        assert emu.history.enable[-1] and emu.history.tau[-1] == pytest.approx(1.0)
    finally:
        node.shutdown()
        plant.stop()
        emu.stop()


def test_session_frames_match_the_dbc_bit_for_bit():
    db = load_dbc()
    leg = LegIdentity.from_params("rig_like", {"J": 0.457, "torque_limit": 25.0})
    req = pack_request(KEY, bytes(range(16)), 3)
    rsp = pack_response(KEY, bytes(range(16)), bytes(range(16, 32)), status="busy", rig_id="emu1", leg=leg, alive=4)
    r = db.get_message_by_name("SessionRequest").decode(bytes(req), decode_choices=False)
    assert r["ProtocolVersion"] == 2 and r["AliveCounter"] == 3 and r["HostNonce_Lo"] == int.from_bytes(bytes(range(8)), "little")
    assert r["Checksum"] == frame_crc(0x700, req[:-1])
    s = db.get_message_by_name("SessionResponse").decode(bytes(rsp), decode_choices=False)
    assert s["SessionStatus"] == 2 and s["AliveCounter"] == 4
    assert s["RigId"].to_bytes(8, "little").rstrip(b"\0") == b"emu1"
    assert s["LegPreset"].to_bytes(8, "little").rstrip(b"\0") == b"rig_like"
    assert s["LegDigest"].to_bytes(8, "little") == leg.digest
    assert s["LegInertia"] == pytest.approx(0.457) and s["TorqueLimit"] == pytest.approx(25.0)
    assert isinstance(db, cantools.database.can.Database)


def test_the_console_builds_its_can_plant_for_its_own_leg_and_an_emulator_of_another_is_refused(channel, monkeypatch):
    """console.live._build: the CAN plant of a trial expects the preset the controller models."""
    from concurrent.futures import ThreadPoolExecutor
    from types import SimpleNamespace

    from backend.safety import Safety
    from console.live._build import build_trial
    from console.live.spec import RING_JOINTS, TrialSpec

    monkeypatch.setattr("console.live._build._warm_up", lambda *a, **k: None)  # the offline warm-up is not under test
    emu = RigEmulator(SimPlant(make_pilot("sine"), *preset("paper")), channel=channel, pairing_key=KEY).start()
    pool = ThreadPoolExecutor(1)
    try:
        host = SimpleNamespace(dt=1e-3, store=None, learn_pool=pool, ring=None, ring_joints=RING_JOINTS, safety=Safety())
        spec = TrialSpec(plant="can", preset="rig_like", plant_kwargs={"channel": channel, "pairing_key": KEY})
        engine = build_trial(host, spec)
        assert engine.plant.expect_leg == leg_identity(*preset("rig_like"))
        with pytest.raises(PlantFault, match="can_session: rig 'emulator' is leg preset 'paper'"):
            engine.start()
        engine.plant.stop()
    finally:
        pool.shutdown()
        emu.stop()


def test_when_host_frames_stop_the_rig_stays_disabled_until_the_authenticated_reset(channel):
    emu, plant = _pair(channel, emu_opts={"host_timeout_s": 0.25})
    try:
        assert _ticks(plant, 30) == [] and emu.history.enable[-1]
        time.sleep(0.8)  # the host goes quiet with the drive enabled
        assert emu._rig_fault == RIG_FAULT["command_timeout"]
        faults = _ticks(plant, 30, t0=0.5)  # the host comes back: the rig does not
        assert "can_rig_fault" in faults and not any(emu.history.enable[-25:])
        plant.reset_rig()
        _ticks(plant, 30, t0=1.0)
        assert emu._rig_fault == 0 and emu.history.enable[-1]
    finally:
        plant.stop()
        emu.stop()

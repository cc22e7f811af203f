"""CanPlant against the rig emulator: malformed traffic counted frame by frame, the CAN log read back,
construction errors naming the field, the reader's and the log writer's threads."""

from __future__ import annotations

import random
import time

import can
import pytest

from backend.can_rig import REJECT_KINDS, CanConfig, CanPlant, Codec, frame_crc
from backend.params import ParameterError
from backend.plant import PlantFault, create_plant
from backend.types import Command
from sim.plant import SimPlant
from sim.rig_emulator import RigEmulator
from sim.scenarios import build_engine, run_trial
from tests.can_rig_helpers import LOCKSTEP, _channel, _emulator, _FlakyBus


@pytest.fixture
def channel():
    return _channel()


# -- malformed traffic ------------------------------------------------------------------


def _malformed(codec: Codec, n: int, seed: int = 7):
    """n frames, each malformed in a known way: (message, expected kind)."""
    rng = random.Random(seed)
    rig_ids = [s.frame_id for s in codec.by_name.values() if "RIG" in s.senders]
    foreign = [i for i in range(0x800) if i not in codec.by_id]
    out = []
    for i in range(n):
        r = i % 5
        if r == 0:  # wrong DLC
            fid = rng.choice(rig_ids)
            good = codec.by_id[fid].length
            data = bytes(rng.getrandbits(8) for _ in range(rng.choice([d for d in range(9) if d != good])))
            out.append((can.Message(arbitration_id=fid, data=data, is_extended_id=False), "bad_dlc"))
        elif r == 1:  # unknown standard ID
            data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))
            out.append((can.Message(arbitration_id=rng.choice(foreign), data=data, is_extended_id=False), "unknown_id"))
        elif r == 2:  # random bytes on a rig ID (a CRC that matches by chance is broken on purpose)
            fid = rng.choice(rig_ids)
            data = bytearray(rng.getrandbits(8) for _ in range(codec.by_id[fid].length))
            if frame_crc(fid, data[:-1]) == data[-1]:
                data[-1] ^= 0xFF
            out.append((can.Message(arbitration_id=fid, data=data, is_extended_id=False), "bad_checksum"))
        elif r == 3:  # a well-formed frame with a bad checksum
            data = Codec(codec.db, node="RIG").encode("JointState", {"Angle": 0.1}, i) if i % 2 else None
            data = data if data is not None else bytearray(codec.by_name["JointState"].length)
            data[-1] ^= 0x5A if frame_crc(0x100, data[:-1]) == data[-1] else 0x00
            out.append((can.Message(arbitration_id=0x100, data=data, is_extended_id=False), "bad_checksum"))
        else:  # extended ID
            out.append((can.Message(arbitration_id=rng.getrandbits(29), data=b"\x00" * 8, is_extended_id=True), "unknown_id"))
    return out


def test_100k_malformed_frames_on_the_bus_are_all_counted(channel):
    emu = _emulator(channel)
    node = can.Bus(interface="virtual", channel=channel)
    try:
        plant = CanPlant(channel=channel, **LOCKSTEP)
        plant.start()
        frames = _malformed(plant.codec, 100_000)
        want: dict[str, int] = {}
        for _, kind in frames:
            want[kind] = want.get(kind, 0) + 1
        base = dict(plant.counters)
        for msg, _ in frames:
            node.send(msg)
        deadline = time.time() + 60
        while plant.counters["rx_frames"] - base["rx_frames"] < 100_000 and time.time() < deadline:
            time.sleep(0.05)
        got = {k: plant.counters[k] - base[k] for k in ("bad_dlc", "bad_checksum", "unknown_id")}
        assert got == want
        assert plant.counters["rx_frames"] == plant.counters["valid"] + plant.rejected() + plant.counters["unknown_id"]
        assert plant._reader is not None and plant._reader.alive
        # the flood trips the integrity check once the engine looks, then the rig is usable again
        reasons = []
        for k in range(12):
            try:
                plant.read(k * plant.dt, plant.dt)
            except PlantFault as exc:
                reasons.append(exc.reason.split(":")[0])
            plant.write(Command(tau=0.0, enable=False))
        assert reasons and set(reasons) == {"can_integrity"}
        plant.read(0.1, plant.dt)  # healthy again
        plant.stop()
    finally:
        node.shutdown()
        emu.stop()


# -- logging -------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_can_traffic_is_logged_and_reads_back(channel, tmp_path, suffix):
    emu = _emulator(channel)
    path = tmp_path / f"trial{suffix}"
    try:
        plant = CanPlant(channel=channel, log_path=path, **LOCKSTEP)
        eng = build_engine(plant=plant)
        run_trial(eng, 0.2)
    finally:
        emu.stop()
    n_frames = plant.counters["tx_frames"] + plant.counters["rx_frames"]
    assert plant.counters["log_errors"] == 0
    msgs = list(can.LogReader(str(path)))
    assert len(msgs) == n_frames
    codec = Codec(node="HOST")
    js = [m for m in msgs if m.arbitration_id == 0x100]
    assert len(js) >= 200
    assert all(codec.check(m.arbitration_id, m.data)[0] is None for m in js)
    assert any(m.arbitration_id == 0x80 for m in msgs)  # our own TorqueCommands are in it too


def test_start_log_and_stop_log_per_trial(channel, tmp_path):
    emu = _emulator(channel)
    try:
        plant = CanPlant(channel=channel, **LOCKSTEP)
        eng = build_engine(plant=plant)
        eng.start()
        assert plant.log_path is None
        plant.start_log(tmp_path / "a.blf")
        eng.run_lockstep(50)
        n_a = plant.stop_log()
        plant.start_log(tmp_path / "b.log")
        eng.run_lockstep(50)
        eng.stop()
    finally:
        emu.stop()
    assert n_a > 100 and len(list(can.LogReader(str(tmp_path / "a.blf")))) == n_a
    assert len(list(can.LogReader(str(tmp_path / "b.log")))) > 100


# -- construction ----------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [dict(kind="explode"), dict(kind="drop", prob=1.5), dict(kind="corrupt", messages=("TorqueCommand",))])
def test_bad_fault_injection_names_the_argument(kwargs):
    emu = RigEmulator(SimPlant())
    with pytest.raises(ParameterError, match="RigEmulator.inject"):
        emu.inject(kwargs.pop("kind"), **kwargs)


def test_create_plant_can_with_options():
    plant = create_plant("can", interface="virtual", channel="x", bitrate=500_000, watchdog_periods=3)
    assert isinstance(plant, CanPlant) and plant.config.watchdog_periods == 3 and plant.bitrate == 500_000


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(watchdog_periods=0), "CanConfig.watchdog_periods"),
        (dict(rx_wait=-1.0), "CanConfig.rx_wait"),
        (dict(no_such_option=1), "CanConfig.no_such_option"),
        (dict(interface="nonsense"), "CanPlant.interface"),
        (dict(dt=1.0), "CanPlant.dt"),
        (dict(bitrate=12), "CanPlant.bitrate"),
    ],
)
def test_bad_configuration_names_the_field(kwargs, field):
    with pytest.raises(ParameterError) as err:
        CanPlant(**kwargs)
    assert err.value.field == field


def test_every_fault_name_has_a_telemetry_code():
    from backend.can_rig import FAULT_PREFIXES, CanFault
    from backend.safety import FAULT_CODES

    assert set(FAULT_PREFIXES) <= set(FAULT_CODES)
    exc = CanFault("can_watchdog: no valid JointState for 5 periods")
    assert isinstance(exc, PlantFault) and exc.name == "can_watchdog" and exc.reason.endswith("periods")


def test_status_fields_are_flat_numbers(channel):
    emu = _emulator(channel)
    try:
        plant = CanPlant(channel=channel, **LOCKSTEP)
        run_trial(build_engine(plant=plant), 0.1)
    finally:
        emu.stop()
    f = plant.status_fields()
    assert all(isinstance(v, float) for v in f.values())
    assert f["can_valid"] > 200 and f["can_rejected"] == 0 and 0 < f["can_rtt_max_ms"] < 100
    assert plant.status_fields()["can_rtt_max_ms"] == 0.0  # the maximum is per call


def test_config_defaults_match_the_issue():
    c = CanConfig()
    assert c.watchdog_periods == 5
    assert c.pilot_watchdog_periods == 5 and c.max_age == 3  # the loopback tuning did not loosen them
    assert set(REJECT_KINDS) <= set(CanPlant().counters)


def test_wall_clock_emulator_zeroes_torque_without_commands(channel):
    emu = _emulator(channel, clock="wall", cmd_timeout_steps=20)
    try:
        plant = CanPlant(channel=channel, rx_wait=0.005)
        plant.start()
        for k in range(100):
            plant.read(k * 1e-3, 1e-3)
            plant.write(Command(tau=0.5))
            time.sleep(0.001)
        assert emu.history.enable[-1] is True
        time.sleep(0.2)  # no commands: the rig's own watchdog takes the torque off
        assert emu.history.enable[-1] is False and emu.history.tau[-1] == 0.0
        plant.stop()
    finally:
        emu.stop()


def test_bus_reader_survives_recv_and_handler_exceptions(channel):
    from backend.can_rig import BusReader

    bus = _FlakyBus(channel)
    tx = can.Bus(interface="virtual", channel=channel)
    got, errors = [], []

    def on_message(msg):
        if msg.arbitration_id == 0x666:
            raise ValueError("handler bug")
        got.append(msg.arbitration_id)

    reader = BusReader(bus, on_message, lambda exc, where: errors.append((type(exc).__name__, where))).start()
    try:
        bus.raise_next = 5
        for fid in (0x1, 0x666, 0x2):
            tx.send(can.Message(arbitration_id=fid, is_extended_id=False))
        deadline = time.time() + 5
        while len(got) < 2 and time.time() < deadline:
            time.sleep(0.01)
        assert got == [0x1, 0x2] and reader.alive
        assert errors.count(("CanOperationError", "recv")) == 5 and ("ValueError", "handler") in errors
    finally:
        reader.stop()
        tx.shutdown()
        bus.shutdown()
    assert not reader.alive


def test_start_freezes_the_garbage_collector_unless_told_not_to(channel):
    import gc

    emu = _emulator(channel)
    try:
        gc.unfreeze()
        plant = CanPlant(channel=channel, gc_freeze=False, **LOCKSTEP)
        plant.start()
        plant.stop()
        assert gc.get_freeze_count() == 0
        plant = CanPlant(channel=channel, **LOCKSTEP)
        plant.start()
        assert gc.get_freeze_count() > 1000  # modules, the DBC, the emulator: out of the collector's view
        assert plant.missed_periods == 0
        plant.read(0.0, 1e-3)
        plant.read(0.0, 1e-3)  # no command in between: no new JointState
        assert plant.missed_periods == 1
        plant.stop()
    finally:
        emu.stop()
    with pytest.raises(ParameterError, match="CanConfig.gc_freeze"):
        CanConfig(gc_freeze="yes")


def test_the_log_writer_leaves_sched_fifo_to_the_real_time_threads(tmp_path):
    import os
    import threading

    from backend.can_rig._log import CanLog

    if not hasattr(os, "sched_setscheduler"):
        pytest.skip("no sched_setscheduler here")
    box = {}

    def fifo_thread():  # like the engine's command thread: SCHED_FIFO, starts the log
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except OSError:
            box["skip"] = True
            return
        log = CanLog(tmp_path / "t.log")
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            policy = os.sched_getscheduler(log._thread.native_id)
            if policy == os.SCHED_OTHER:
                break
            time.sleep(0.01)
        box["policy"] = policy
        log.close()

    th = threading.Thread(target=fifo_thread)
    th.start()
    th.join(5)
    if box.get("skip"):
        pytest.skip("SCHED_FIFO not permitted here")
    assert box["policy"] == os.SCHED_OTHER

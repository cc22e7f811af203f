"""CanPlant against the rig emulator on python-can's in-process ``virtual`` bus.

Back to back: the same closed-loop trial over CAN and on the direct SimPlant;
every injected fault ends in zero torque within the watchdog window with a
latched, named fault; malformed traffic is counted frame by frame; the CAN log
reads back.
"""

from __future__ import annotations

import math
import random
import time
import uuid

import can
import numpy as np
import pytest

from backend.can_rig import REJECT_KINDS, RIG_FAULT, SECURED_LEN, CanConfig, CanPlant, Codec, frame_crc
from backend.params import ParameterError
from backend.plant import PlantFault, create_plant
from backend.types import Command
from sim.pilots import make_pilot
from sim.plant import SimPlant
from sim.rig_emulator import RigEmulator
from sim.scenarios import build_engine, metrics, run_trial

LOCKSTEP = dict(rx_wait=0.1)  # offline engine vs emulator thread: wait for the answer to each command


def _channel() -> str:
    return f"test-{uuid.uuid4().hex[:8]}-7654321"  # digits at the end: BLF channel numbering must cope


@pytest.fixture
def channel():
    return _channel()


def _emulator(channel: str, pilot: str = "sine", **opts) -> RigEmulator:
    return RigEmulator(SimPlant(make_pilot(pilot)), channel=channel, **opts).start()


def _rmse(e) -> float:
    e = np.asarray(e)
    return math.sqrt(float(np.mean(e * e)))


# -- back to back: CAN vs direct ---------------------------------------------------


@pytest.mark.parametrize(
    "controller, pilot, model_error",
    [("mip", "sine", 0.0), ("mip", "sine", 0.1), ("sac", "sine", 0.0), ("mip", "multi", 0.0)],
)
def test_closed_loop_over_can_tracks_like_the_direct_plant(channel, controller, pilot, model_error):
    duration = 4.0
    direct = run_trial(build_engine(controller=controller, pilot=pilot, model_error=model_error), duration)
    rmse_direct = metrics(direct)["rmse"]
    emu = _emulator(channel, pilot)
    try:
        plant = CanPlant(channel=channel, **LOCKSTEP)
        eng = build_engine(controller=controller, pilot=pilot, model_error=model_error, plant=plant)
        run_trial(eng, duration)
    finally:
        emu.stop()
    assert eng.safety.fault is None, eng.safety.fault_detail
    h = emu.history
    n = direct.n  # ticks 0 .. n-1; emulator step s is the state at tick s (drop the steps of stop())
    steps = np.asarray(h.step)
    e = (np.asarray(h.theta_h) - np.asarray(h.theta))[steps <= n - 1]
    ratio = _rmse(e) / rmse_direct
    assert abs(ratio - 1.0) <= 0.2, f"RMSE over CAN / direct = {ratio:.3f}"
    d = plant.diagnostics()
    assert d["rejected"] == 0 and d["counters"]["lost_frames"] == 0


# -- faults -> zero torque -------------------------------------------------------------

FAULT_AT = 300  # emulator step from which the fault acts: the host's tick FAULT_AT is the first one affected


class _Recorder:
    """Per tick (by state.t): (enable, tau, fault code).  The engine publishes nothing on the tick a
    PlantFault is raised (it writes ZERO_COMMAND): such a tick is recorded as (False, 0.0, -1)."""

    def __init__(self) -> None:
        self.by_tick: dict[int, tuple[bool, float, int]] = {}

    def __call__(self, state, pred, cmd, fault) -> None:
        self.by_tick[round(state.t / 1e-3)] = (bool(cmd.enable), float(cmd.tau), int(fault))

    @property
    def rows(self) -> list[tuple[bool, float, int]]:
        n = max(self.by_tick) + 1
        return [self.by_tick.get(k, (False, 0.0, -1)) for k in range(n)]


def _run_fault(channel, inject, *, ticks=FAULT_AT + 60, plant_opts=None, bus=None, on_tick=None):
    emu = _emulator(channel)
    try:
        inject(emu)
        kw = dict(LOCKSTEP, **(plant_opts or {}))
        plant = CanPlant(channel=channel, bus=bus, **kw) if bus is not None else CanPlant(channel=channel, **kw)
        rec = _Recorder()
        eng = build_engine(controller="mip", pilot="sine", plant=plant, sink=rec)
        eng.start()
        for k in range(ticks):
            if on_tick is not None:
                on_tick(k, emu, eng)
            eng.tick()  # never raises
        eng.stop()
    finally:
        emu.stop()
    return eng, plant, emu, rec


def _zero_latency(eng, emu, rec, first_bad_tick):
    """(host periods until zero torque is written, counting the first bad tick as 1; emulator steps until it is applied)."""
    rows = rec.rows
    assert all(en for en, _, _ in rows[:first_bad_tick]), "torque was already off before the fault"
    host = next(k for k in range(first_bad_tick, len(rows)) if not rows[k][0] and rows[k][1] == 0.0)
    assert all(not en and tau == 0.0 for en, tau, _ in rows[host:]), "torque came back while latched"
    h = emu.history
    step = next(s for s, en, tau in zip(h.step, h.enable, h.tau) if s > first_bad_tick and not en and tau == 0.0)
    return host - first_bad_tick + 1, step - first_bad_tick


FAULT_CASES = [
    # id, inject(emu), expected reason prefix
    ("drop", lambda e: e.inject("drop", at_step=FAULT_AT), "can_watchdog"),
    ("delay-4", lambda e: e.inject("delay", steps=4, at_step=FAULT_AT), "can_watchdog"),
    ("delay-50", lambda e: e.inject("delay", steps=50, at_step=FAULT_AT), "can_watchdog"),
    ("corrupt", lambda e: e.inject("corrupt", at_step=FAULT_AT), "can_watchdog"),
    ("freeze", lambda e: e.inject("freeze", at_step=FAULT_AT), "can_watchdog"),
    ("silent", lambda e: e.inject("silent", at_step=FAULT_AT), "can_watchdog"),
    ("garbage", lambda e: e.inject("garbage", per_step=8, at_step=FAULT_AT), "can_integrity"),
    ("corrupt-pilot", lambda e: e.inject("corrupt", messages=("PilotState",), at_step=FAULT_AT), "can_watchdog"),
]


@pytest.mark.parametrize("inject, reason", [c[1:] for c in FAULT_CASES], ids=[c[0] for c in FAULT_CASES])
def test_each_injected_fault_gives_zero_torque_within_5_periods(channel, inject, reason):
    eng, plant, emu, rec = _run_fault(channel, inject)
    assert eng.safety.fault == reason  # the named fault, not a generic one
    assert eng.safety.fault_detail.startswith(reason), eng.safety.fault_detail
    assert eng.exceptions == 0, eng.last_error  # only PlantFaults, nothing escaped
    assert len(rec.by_tick) >= FAULT_AT + 60 - 1  # the recording went on: only the faulting tick is unpublished
    host, rig = _zero_latency(eng, emu, rec, FAULT_AT)
    assert host <= 5 and rig <= 5, (host, rig, eng.safety.fault_detail)
    assert rec.rows[-1][2] != 0  # the latched fault code is in the recording
    assert plant.last_fault.split(":")[0] == reason


def test_latched_until_reset_then_torque_resumes(channel):
    def on_tick(k, emu, eng):
        if k == FAULT_AT + 30:
            emu.clear()  # the rig recovers: the latch must hold
        if k == FAULT_AT + 60:
            assert eng.safety.fault is not None
            assert emu._rig_fault == RIG_FAULT["host_fault"]  # the host's Fault heartbeat latched the rig's drive too
            eng.safety.reset()
            eng.plant.reset_rig()  # the authenticated Reset re-arms the rig
        if k == FAULT_AT + 62:
            assert eng.safety.fault is None, eng.safety.fault_detail

    eng, plant, emu, rec = _run_fault(channel, lambda e: e.inject("silent", at_step=FAULT_AT, duration=20), ticks=FAULT_AT + 90, on_tick=on_tick)
    rows = rec.rows
    assert not any(en for en, _, _ in rows[FAULT_AT + 5 : FAULT_AT + 60])  # off while latched, also after the rig recovered
    assert all(en for en, _, _ in rows[FAULT_AT + 61 :])  # on again after the explicit reset
    assert eng.safety.fault is None


def test_rig_estop_button(channel):
    def on_tick(k, emu, eng):
        if k == FAULT_AT:
            emu.press_estop()

    eng, plant, emu, rec = _run_fault(channel, lambda e: None, on_tick=on_tick)
    assert eng.safety.fault in ("can_estop", "plant_status")
    assert "estop" in eng.safety.fault_detail or "0x8" in eng.safety.fault_detail
    host, rig = _zero_latency(eng, emu, rec, FAULT_AT)
    assert host <= 5 and rig <= 5


def test_lost_heartbeats_trip_the_slow_watchdog(channel):
    eng, plant, emu, rec = _run_fault(channel, lambda e: e.inject("drop", messages=("RigHeartbeat",), at_step=FAULT_AT), ticks=FAULT_AT + 120)
    assert eng.safety.fault_detail.startswith("can_heartbeat_lost"), eng.safety.fault_detail
    host, _ = _zero_latency(eng, emu, rec, FAULT_AT)
    assert host <= plant.config.heartbeat_timeout_periods


@pytest.mark.parametrize("steps", [1, 3])
def test_a_delay_within_max_age_is_latency_not_a_fault(channel, steps):
    eng, plant, emu, rec = _run_fault(channel, lambda e: e.inject("delay", steps=steps, at_step=FAULT_AT), ticks=FAULT_AT + 100)
    assert eng.safety.fault is None, eng.safety.fault_detail
    assert plant.max_missed == steps  # the gap while the pipeline fills, then one state per period again
    assert all(en for en, _, _ in rec.rows)


def test_sporadic_drops_are_counted_not_faulted(channel):
    eng, plant, emu, rec = _run_fault(channel, lambda e: e.inject("drop", prob=0.05, at_step=50), ticks=800, plant_opts=dict(rx_wait=0.02))
    assert eng.safety.fault is None, eng.safety.fault_detail
    c = plant.counters
    assert c["lost_frames"] > 20
    assert plant.max_missed >= 1


class _FlakyBus(can.BusABC):
    """A bus whose recv raises on command (python-can #1667: the Notifier would die here)."""

    def __init__(self, channel: str) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel)
        self.raise_next = 0
        self.channel_info = f"flaky:{channel}"
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        if self.raise_next:
            self.raise_next -= 1
            raise can.CanOperationError("injected recv failure")
        return self._inner.recv(timeout), False

    def shutdown(self):
        self._inner.shutdown()
        super().shutdown()


def test_bus_exceptions_fault_and_the_reader_survives(channel):
    bus = _FlakyBus(channel)

    def on_tick(k, emu, eng):
        if k == FAULT_AT:
            bus.raise_next = 3

    try:
        eng, plant, emu, rec = _run_fault(channel, lambda e: None, bus=bus, on_tick=on_tick)
    finally:
        bus.shutdown()
    assert eng.safety.fault_detail.startswith("can_bus_error"), eng.safety.fault_detail
    assert "injected recv failure" in eng.safety.fault_detail
    assert plant.counters["bus_error"] == 3
    host, rig = _zero_latency(eng, emu, rec, FAULT_AT)
    assert host <= 5 and rig <= 5
    # the reader kept reading: valid JointStates arrived after the exceptions
    assert plant.counters["valid"] > 2 * (FAULT_AT + 60) * 0.9


def test_send_failure_is_a_fault(channel):
    class _NoSend(_FlakyBus):
        fail = False

        def send(self, msg, timeout=None):
            if self.fail and msg.arbitration_id == 0x80:
                raise can.CanOperationError("tx buffer full")
            super().send(msg, timeout)

    bus = _NoSend(channel)

    def on_tick(k, emu, eng):
        bus.fail = FAULT_AT <= k < FAULT_AT + 50  # healthy again before Engine.stop (its write would raise)

    try:
        eng, plant, emu, rec = _run_fault(channel, lambda e: None, bus=bus, on_tick=on_tick)
    finally:
        bus.shutdown()
    assert eng.safety.fault_detail.startswith("can_send_error"), eng.safety.fault_detail
    assert plant.counters["tx_errors"] > 0


def test_torque_outside_the_dbc_range_sends_a_disabled_frame(channel):
    emu = _emulator(channel)
    try:
        plant = CanPlant(channel=channel, **LOCKSTEP)
        plant.start()
        plant.read(0.0, plant.dt)
        with pytest.raises(PlantFault, match="can_torque_range"):
            plant.write(Command(tau=400.0))
        time.sleep(0.05)
        assert emu.history.enable[-1] is False and emu.history.tau[-1] == 0.0
        plant.stop()
    finally:
        emu.stop()


def test_start_without_a_rig_faults(channel):
    plant = CanPlant(channel=channel, start_timeout=0.05)
    with pytest.raises(PlantFault, match="can_no_rig"):
        plant.start()
    plant.stop()
    plant.stop()  # idempotent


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
        # protocol 2: a classic frame on a secured ID is rejected before its CRC is looked at;
        # the session frames (not secured) are checked for length and CRC as before
        want = {}
        for msg, kind in frames:
            if kind != "unknown_id" and msg.arbitration_id in plant.codec.secured:
                kind = "unauthenticated"
            want[kind] = want.get(kind, 0) + 1
        got = {k: plant.counters[k] - base[k] for k in want}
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
        # the host trips can_integrity; the rig latched its drive off too (malformed host-ID frames over its rate)
        assert reasons and reasons[0] == "can_integrity" and set(reasons) <= {"can_integrity", "can_rig_fault"}
        assert emu._rig_fault == RIG_FAULT["integrity"]
        plant.reset_rig()  # the authenticated reset re-arms it
        for k in range(110):  # past the sustained-rate window too
            plant.read(0.1 + k * plant.dt, plant.dt)
            plant.write(Command(tau=0.0, enable=False))
        assert emu._rig_fault == 0 and not plant._in_fault  # healthy again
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
    assert all(m.is_fd and len(m.data) == SECURED_LEN for m in js)  # secured frames: PDU + freshness + MAC
    assert all(codec.check(m.arbitration_id, m.data[:8])[0] is None for m in js)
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

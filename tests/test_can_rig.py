"""CanPlant against the rig emulator on python-can's in-process ``virtual`` bus.

Back to back: the same closed-loop trial over CAN and on the direct SimPlant;
every injected fault ends in zero torque within the watchdog window with a
latched, named fault; malformed traffic is counted frame by frame; the CAN log
reads back.
"""

from __future__ import annotations

import time

import can
import numpy as np
import pytest

from backend.can_rig import CanPlant
from backend.plant import PlantFault
from backend.types import Command
from sim.scenarios import build_engine, metrics, run_trial
from tests.can_rig_helpers import LOCKSTEP, _channel, _emulator, _FlakyBus, _rmse


@pytest.fixture
def channel():
    return _channel()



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
            eng.safety.reset()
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

"""The loopback transport: ``mipexo rig-emulator`` as its own process, python-can-remote on 127.0.0.1."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time

import pytest

from backend.can_rig import CanPlant
from backend.params import ParameterError
from backend.plant import PlantFault
from sim.scenarios import build_engine


def _spawn(*extra: str):
    proc = subprocess.Popen(
        # a lockstep host pauses between ticks under load: the rig's host timeout (0.1 s by default) is off here
        [sys.executable, "-m", "console.cli", "rig-emulator", "--port", "0", "--duration", "60", "--host-timeout", "0", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        m = re.search(r"(ws://127\.0\.0\.1:\d+/)", line)
        if m:
            proc.ready_line = line.strip()
            return proc, m.group(1)
        if not line and proc.poll() is not None:
            break
    proc.kill()
    pytest.fail("rig-emulator did not start: " + (proc.stdout.read() or ""))


def _stop(proc) -> str:
    proc.terminate()
    out, _ = proc.communicate(timeout=10)
    return out


@pytest.mark.parametrize("transport", ["remote", "remote-bridge"])
def test_closed_loop_and_a_scheduled_fault_across_processes(transport):
    proc, url = _spawn("--transport", transport, "--fault", "silent@0.5+0.2")
    try:
        plant = CanPlant(interface="remote", channel=url, rx_wait=0.2)
        zero_from = None
        rows = []
        eng = build_engine(controller="mip", plant=plant, sink=lambda s, p, c, f: rows.append((s.t, c.enable)))
        eng.start()
        for k in range(800):
            eng.tick()
            if zero_from is None and eng.safety.fault is not None:
                zero_from = k
        eng.stop()
    finally:
        out = _stop(proc)
    assert eng.exceptions == 0
    assert eng.safety.fault_detail.startswith("can_watchdog"), eng.safety.fault_detail
    assert 500 <= zero_from <= 504, zero_from  # silent from step 500: zero torque by the 5th period
    assert all(en for t, en in rows if t < 0.5)
    rtt = plant.rtt_stats()
    assert rtt["n"] > 400 and rtt["p50_ms"] < 5.0
    assert "rig emulator stopped" in out
    assert "not properly shut down" not in out


def test_the_emulator_refuses_non_loopback_addresses():
    from sim.rig_emulator import RemoteBridge

    with pytest.raises(ParameterError, match="loopback"):
        RemoteBridge("0.0.0.0", 0)
    r = subprocess.run([sys.executable, "-m", "console.cli", "rig-emulator", "--host", "192.0.2.1", "--port", "0", "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "loopback" in r.stderr


def test_the_emulator_tunes_its_process_and_can_be_told_not_to():
    proc, url = _spawn()
    _stop(proc)
    first = proc.ready_line
    assert "gc frozen" in first and "switch interval 50 us" in first, first
    assert "SCHED_FIFO 40" in first or "SCHED_FIFO refused" in first, first  # where permitted
    proc, url = _spawn("--rt-priority", "0", "--no-gc-freeze", "--switch-interval", "0")
    _stop(proc)
    first = proc.ready_line
    assert first.endswith("; SCHED_OTHER"), first
    r = subprocess.run([sys.executable, "-m", "console.cli", "rig-emulator", "--port", "0", "--rt-priority", "120", "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--rt-priority" in r.stderr


def test_gap_histogram():
    from console.bench.can import gap_histogram

    hist, longest = gap_histogram([0, 1, 0, 1, 2, 3, 4, 5, 6, 0, 0, 1, 2])
    assert longest == 6
    assert hist == {"1": 1, "2": 1, "3": 0, "4": 0, "5-9": 1, "10-19": 0, ">=20": 0}
    assert gap_histogram([])[1] == 0


def test_bad_fault_spec_is_refused():
    r = subprocess.run([sys.executable, "-m", "console.cli", "rig-emulator", "--port", "0", "--fault", "explode@1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--fault" in r.stderr


def test_one_emulator_serves_one_host_after_another():
    proc, url = _spawn()
    try:
        for _ in range(2):  # a console runs trial after trial: each start() is a new connection
            plant = CanPlant(interface="remote", channel=url, rx_wait=0.2)
            eng = build_engine(controller="mip", plant=plant)
            eng.start()
            for _ in range(200):
                eng.tick()
            eng.stop()
            assert eng.safety.fault is None, eng.safety.fault_detail
            assert plant.rtt_stats()["n"] >= 199
        first = CanPlant(interface="remote", channel=url, rx_wait=0.2)
        eng = build_engine(controller="mip", plant=first)
        eng.start()
        for _ in range(50):
            eng.tick()
        second = CanPlant(interface="remote", channel=url, rx_wait=0.2)
        refused: list[BaseException] = []

        def connect() -> None:
            try:
                second.start()
            except PlantFault as exc:
                refused.append(exc)

        th = threading.Thread(target=connect)
        th.start()  # a second local client, while the first one keeps ticking
        while th.is_alive():
            eng.tick()
        for _ in range(100):  # and the first host keeps the rig, undisturbed
            eng.tick()
        assert len(refused) == 1 and refused[0].name == "can_bus_error" and "busy" in refused[0].reason
        assert eng.safety.fault is None, eng.safety.fault_detail
        assert first.counters["valid"] > 300 and first.rejected() == 0
        eng.stop()
    finally:
        out = _stop(proc)
    assert "Traceback" not in out, out
    assert "refused" in out and "refused_hosts': 1" in out  # the emulator reports the refused host

"""Fault test: killing the console process mid-trial puts the engine in its safe state
(zero torque, latched "heartbeat_lost"), the engine process then exits on its own, and the
partial .rrd is readable."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest

from backend.safety import FAULT_CODES
from backend.telemetry import SampleRing, StatusBlock, sample_dtype
from console.live.spec import RING_JOINTS
from console.recording.recorder import read_scalars

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


def test_killing_the_console_makes_the_engine_safe(tmp_path):
    api, vport = _free_port(), _free_port()
    rec_dir = tmp_path / "recordings"
    proc = subprocess.Popen(
        [sys.executable, "-m", "console", "serve", "--api-port", str(api), "--viser-port", str(vport), "--recordings", str(rec_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    engine_pid = None
    try:
        names = None
        token = None
        deadline = time.time() + 60
        lines = []
        while time.time() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            t = re.search(r"view \(viser\):\s+\S+\?token=([\w-]+)", line)  # the operator's URL, printed once
            if t:
                token = t.group(1)
            m = re.search(r"shared memory:\s+(\S+)\s+(\S+)", line)
            if m:
                names = m.groups()
                break
        assert names and token, "".join(lines)
        auth = {"Authorization": f"Bearer {token}"}
        base = f"http://127.0.0.1:{api}"
        for _ in range(100):
            try:
                httpx.get(base + "/api/status", headers=auth, timeout=1).raise_for_status()
                break
            except httpx.HTTPError:
                time.sleep(0.1)
        r = httpx.post(base + "/api/trials", json={"controller": "mip"}, headers=auth, timeout=20)
        assert r.status_code == 201, r.text
        trial_id = r.json()["id"]
        status = StatusBlock(name=names[1], create=False)
        ring = SampleRing(name=names[0], create=False, dtype=sample_dtype(RING_JOINTS))  # the console's record layout
        engine_pid = int(status.read()["pid"])
        time.sleep(1.5)
        assert status.read()["trial_active"] == 1.0 and status.read()["fault_code"] == 0
        ring_before = ring.written

        proc.send_signal(signal.SIGKILL)  # the console dies mid-trial
        t_kill = time.monotonic()
        proc.wait(5)

        deadline = t_kill + 2.0
        st = status.read()
        while time.monotonic() < deadline and st["fault_code"] != FAULT_CODES["heartbeat_lost"]:
            time.sleep(0.005)
            st = status.read()
        t_safe = time.monotonic() - t_kill
        assert st["fault_code"] == FAULT_CODES["heartbeat_lost"], st
        assert t_safe < 0.6  # the pipe closes at once; the 0.5 s heartbeat timeout is the backstop
        assert st["console_alive"] == 0.0
        time.sleep(0.1)
        reader = ring.reader()
        reader.pos = ring.written - 50
        last = reader.poll()
        assert len(last) == 50 and ring.written > ring_before
        assert (last["tau_cmd"] == 0.0).all() and (last["fault"] == FAULT_CODES["heartbeat_lost"]).all()

        # the orphaned engine stays safe for its grace period, then exits by itself
        deadline = time.time() + 10
        while time.time() < deadline and _pid_alive(engine_pid):
            time.sleep(0.1)
        assert not _pid_alive(engine_pid)
        assert status.read()["alive"] == 0.0
        ring.close()
        status.close()

        # the partial recording is readable
        path = rec_dir / f"{trial_id}.rrd"
        assert path.exists()
        cols = read_scalars(path, ["/angles/theta", "/torques/tau_h"])
        t, _ = cols["/angles/theta"]
        assert len(t) > 500 and t[0] == 0
        assert np.all(np.diff(t) == 1)  # what is there is contiguous from the first tick
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        if engine_pid and _pid_alive(engine_pid):
            os.kill(engine_pid, signal.SIGKILL)


def test_silent_console_trips_the_heartbeat_watchdog(tmp_path):
    """The console process alive but its heartbeat stopped (e.g. hung): the engine goes safe after the timeout."""
    from console.live.runtime import Runtime

    with Runtime(recordings=tmp_path, record=False, heartbeat_timeout=0.3) as rt:
        rt.start_trial(controller="mip", source="test")
        time.sleep(0.5)
        assert rt.engine_status()["fault_code"] == 0
        real_send = rt.client.send
        rt.client.send = lambda kind, **kw: None if kind == "heartbeat" else real_send(kind, **kw)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3 and rt.engine_status()["fault_code"] != FAULT_CODES["heartbeat_lost"]:
            time.sleep(0.01)
        elapsed = time.monotonic() - t0
        assert rt.engine_status()["fault_code"] == FAULT_CODES["heartbeat_lost"]
        assert 0.15 < elapsed < 0.8  # the 0.3 s timeout (+ up to one heartbeat period already elapsed)
        time.sleep(0.1)
        assert (rt.history.last(20)["tau_cmd"] == 0.0).all()
        rt.client.send = real_send
        time.sleep(0.3)
        assert rt.engine_status()["fault_code"] == FAULT_CODES["heartbeat_lost"]  # latched, heartbeat back or not
        rt.stop_trial(source="test")
        rt.reset_fault(source="test")
        assert rt.fault is None

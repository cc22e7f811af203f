"""Engine supervision: SIGKILL of the engine mid-trial latches ``engine_lost`` within 100 ms (from the
latch's own timestamp, in the status and in the WebSocket event), the trial is stopped with that
reason and its recording finalised and readable; commands that need the engine answer 503;
``POST /api/engine/restart`` brings up a fresh idle engine and a new trial runs."""

from __future__ import annotations

import os
import signal
import time
import warnings

import numpy as np
import pytest
from fastapi.testclient import TestClient

from console.live.runtime import Runtime
from console.security import Security
from console.web.api import create_app

pytestmark = pytest.mark.slow


def ticks_in_file(path) -> np.ndarray:
    """Unique ticks of every non-static chunk with a ``tick`` timeline (independent of the layout)."""
    from rerun.chunk import RrdReader

    seen = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # footer-less stream
        for ch in RrdReader(str(path)).stream():
            if ch.is_static:
                continue
            rb = ch.to_record_batch()
            if "tick" in rb.schema.names and any(n.startswith("Scalars:") for n in rb.schema.names):
                seen.append(np.asarray(rb.column(rb.schema.names.index("tick")).to_numpy(zero_copy_only=False), dtype=np.int64))
    return np.unique(np.concatenate(seen)) if seen else np.zeros(0, np.int64)


def _wait(cond, timeout: float = 20.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def test_engine_killed_mid_trial(tmp_path):
    sec = Security.create(ports=(8000,))
    with Runtime(recordings=tmp_path / "rec", rate=1000.0) as rt, TestClient(create_app(rt, security=sec), base_url="http://127.0.0.1:8000", headers=sec.bearer()) as api:
        r = api.post("/api/trials", json={"controller": "mip", "duration": 30})
        assert r.status_code == 201, r.text
        first = r.json()
        _wait(lambda: len(rt.history.last(1)) and rt.history.last(1)["tick"][0] > 800, what="800 ticks")
        assert api.put("/api/gains", json={"k_s": 120.0}).status_code == 200
        pid = rt.engine_pid
        assert api.get("/api/status").json()["engine_pid"] == pid
        with api.websocket_connect("ws://127.0.0.1:8000/api/telemetry?rate=20") as ws:
            assert ws.receive_json()["type"] == "hello"
            t_kill = time.time()
            os.kill(pid, signal.SIGKILL)
            _wait(lambda: rt.engine_lost, 5.0, "engine_lost")
            for _ in range(500):  # the event reaches the WebSocket client (samples come at 20 Hz meanwhile)
                msg = ws.receive_json()
                if msg["type"] == "event" and msg["data"].get("fault") == "engine_lost":
                    break
            else:
                raise AssertionError("no engine_lost event on the WebSocket")
        # latency from the latch's own timestamps, not from a sleep
        assert msg["time"] - t_kill <= 0.100, msg["time"] - t_kill
        st = api.get("/api/status").json()
        assert st["fault"] == "engine_lost" and "signal 9" in st["fault_detail"]
        assert st["engine"]["lost"]["time"] - t_kill <= 0.100
        assert st["engine_pid"] == pid and st["engine_alive"] is False
        assert set(st["stale"]) >= {"loop", "gains_applied"} and st["loop"]["stale"] and st["loop"]["rate_hz"] == 0.0
        # the trial was stopped with that reason, its recording finalised and readable, counts truthful
        _wait(lambda: rt.trial is None, 2.0, "the trial to stop")
        last = rt.last_trial
        assert last["id"] == first["id"] and last["stop_reason"] == "engine_lost"
        summ = last["recording_summary"]
        assert summ["complete"] and summ["failed"] is None
        in_file = ticks_in_file(summ["file"])
        assert summ["ticks_kept"] == len(in_file) > 800
        assert summ["ticks_kept"] + summ["ticks_lost"] == last["ticks"]
        # commands that need the engine: 503, not a silent 200
        r = api.put("/api/gains", json={"k_s": 130.0})
        assert r.status_code == 503 and "restart" in r.json()["detail"]
        assert rt.gains.current.k_s == 120.0
        assert api.post("/api/trials", json={}).status_code == 409
        assert api.post("/api/estop/reset").status_code == 409
        # restart: a fresh engine, idle, no fault; a new trial runs on it
        r = api.post("/api/engine/restart")
        assert r.status_code == 200, r.text
        assert r.json()["engine_pid"] != pid and r.json()["fault"] is None
        st = api.get("/api/status").json()
        assert st["fault"] is None and st["engine_alive"] and st["stale"] == [] and st["trial"] is None
        assert st["gains"]["k_s"] == 120.0
        assert api.post("/api/engine/restart").status_code == 409  # it runs: nothing to restart
        assert api.post("/api/trials", json={"duration": 10}).status_code == 201
        _wait(lambda: rt.history.last(1)["trial"][0] == first["number"] + 1 and rt.history.last(1)["tick"][0] > 300, what="the new trial's ticks")
        assert _wait(lambda: rt.status()["gains_applied"]["k_s"] == 120.0, 2.0, "gains applied by the new engine")
        done = api.post("/api/trials/current/stop").json()
        assert done["ticks"] > 300 and done["recording_summary"]["ticks_lost"] == 0
        assert done["recording_summary"]["ticks_kept"] == len(ticks_in_file(done["recording_summary"]["file"]))


def test_hung_engine_is_lost_and_killed(tmp_path):
    """An engine that stops publishing (SIGSTOP: alive, silent) is latched lost after stall_timeout and killed."""
    events = []
    with Runtime(recordings=tmp_path / "rec", rate=1000.0, record=False) as rt:
        rt.subscribe(events.append)
        rt.start_trial(controller="sac", source="test")
        _wait(lambda: len(rt.history.last(1)) and rt.history.last(1)["tick"][0] > 200, what="200 ticks")
        pid = rt.engine_pid
        t_stop = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        try:
            lost = _wait(lambda: rt.engine_lost, 10.0, "engine_lost")
        finally:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        assert "stopped publishing" in lost["reason"]
        assert lost["mono"] - t_stop >= rt.stall_timeout - 0.1  # not before the engine was silent that long
        _wait(lambda: not rt._proc.is_alive(), 5.0, "the hung engine to be killed")
        assert rt.last_trial["stop_reason"] == "engine_lost"
        assert [e for e in events if e.data.get("fault") == "engine_lost"]
        rt.restart_engine(source="test")
        assert rt.fault is None and rt.engine_pid != pid

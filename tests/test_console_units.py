"""Units of the live path: the shared-memory ring, the status seqlock, the real-time clock,
the heartbeat, the live pilot, the request models, the slider ranges and mipexo replay."""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest

from backend.heartbeat import Heartbeat
from backend.params import ParameterError
from backend.realtime import RealtimeClock, percentile_from_hist, try_realtime
from backend.telemetry import SAMPLE_DTYPE, SampleRing, StatusBlock


def _rec(i: int) -> tuple:
    vals = [0.0] * len(SAMPLE_DTYPE.names)
    vals[0] = i
    vals[SAMPLE_DTYPE.names.index("theta")] = float(i)
    return tuple(vals)


@pytest.fixture
def ring():
    r = SampleRing(64)
    yield r
    r.close()


def test_ring_delivers_in_order_across_the_wrap(ring):
    rd = ring.reader()
    got = []
    for i in range(300):
        ring.publish(_rec(i))
        if i % 7 == 0:
            got.append(rd.poll())
    got.append(rd.poll())
    ticks = np.concatenate(got)["tick"]
    assert list(ticks) == list(range(300)) and rd.lost == 0


def test_slow_reader_counts_what_it_lost(ring):
    rd = ring.reader()
    for i in range(1000):
        ring.publish(_rec(i))
    out = rd.poll()
    assert rd.lost + len(out) == 1000  # nothing vanishes uncounted
    assert list(out["tick"]) == list(range(1000 - len(out), 1000))
    assert len(out) == ring.capacity - 1


def test_reader_drops_records_overwritten_while_it_copied(ring, monkeypatch):
    rd = ring.reader()
    for i in range(10):
        ring.publish(_rec(i))
    real = ring.records

    class Lapping:  # the writer laps the reader between its copy and its re-check
        def __getitem__(self, k):
            out = real[k].copy()
            for j in range(10, 10 + ring.capacity):
                ring.hdr[2] = j  # counter moves on
            return out

    monkeypatch.setattr(ring, "records", Lapping())
    out = rd.poll()
    assert len(out) + rd.lost == 10 and rd.lost > 0


def test_attached_ring_sees_the_writer(ring):
    other = SampleRing(name=ring.name, create=False, untrack=False)  # same process as the creator
    rd = other.reader()
    ring.publish(_rec(5))
    assert list(rd.poll()["tick"]) == [5]
    other.close()
    with pytest.raises(ValueError):
        StatusBlock(name=None, create=False)


def test_status_block_round_trip():
    s = StatusBlock()
    try:
        s.write({"rate_achieved": 999.5, "fault_code": 7})
        other = StatusBlock(name=s.name, create=False, untrack=False)
        v = other.read()
        assert v["rate_achieved"] == 999.5 and v["fault_code"] == 7
        other.close()
    finally:
        s.close()


class FakeTime:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_clock_keeps_absolute_deadlines_counts_overruns_and_skips(monkeypatch):
    ft = FakeTime()
    clock = RealtimeClock(1000.0)
    clock._now = ft
    monkeypatch.setattr(time, "sleep", lambda s: setattr(ft, "t", ft.t + s))
    clock.start()
    deadlines = []
    for k in range(5):  # on time
        clock.wait()
        deadlines.append(ft.t)
        ft.t += 0.0002  # work
        clock.done()
    assert np.allclose(np.diff(deadlines), 1e-3)
    assert clock.overruns == 0
    clock.wait()
    ft.t += 0.0035  # a tick 3.5 periods long
    clock.done()
    assert clock.overruns == 1 and clock.skipped == 2  # skipped, not burst
    clock.wait()  # the one deadline still within a period of "now": run at once (late) ...
    assert clock.last_err == pytest.approx(0.5e-3)
    clock.done()
    clock.wait()  # ... then back on the original grid
    assert clock.last_err == pytest.approx(0.0, abs=1e-9)
    assert (ft.t - clock._t0) / 1e-3 == pytest.approx(round((ft.t - clock._t0) / 1e-3))


def test_clock_rate_range_and_real_wait():
    with pytest.raises(ParameterError):
        RealtimeClock(100.0)
    with pytest.raises(ParameterError):
        RealtimeClock(5000.0)
    c = RealtimeClock(2000.0)
    c.start()
    t0 = time.perf_counter()
    for _ in range(200):
        c.wait()
        c.done()
    el = time.perf_counter() - t0
    assert 0.09 < el < 0.2
    assert c.stats.count == 200 and c.stats.percentile(50) < 2e-3


def test_percentiles_from_histogram():
    h = np.zeros(20_000, dtype=np.int64)
    h[10] = 99
    h[500] = 1
    assert percentile_from_hist(h, 50) == pytest.approx(11e-6)
    assert percentile_from_hist(h, 99) == pytest.approx(11e-6)
    assert percentile_from_hist(h, 99.9) == pytest.approx(501e-6)


def test_try_realtime_never_raises():
    r = try_realtime(10)
    assert r.policy in ("SCHED_FIFO", "SCHED_OTHER")
    if r.policy == "SCHED_FIFO":  # give it back: pytest must not run real-time
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def test_heartbeat_expiry_and_cut():
    ft = FakeTime()
    hb = Heartbeat(0.5, clock=ft)
    ft.t += 0.4
    assert not hb.expired(ft.t)
    ft.t += 0.2
    assert hb.expired(ft.t) and "no console heartbeat" in hb.reason(ft.t)
    hb.beat()
    assert not hb.expired(ft.t)
    hb.cut("console pipe closed")
    assert hb.expired(ft.t) and hb.is_cut and hb.reason() == "console pipe closed"
    with pytest.raises(ParameterError):
        Heartbeat(0.0)


def test_live_pilot_changes_smoothly():
    from sim.rig_like import LivePilot

    p = LivePilot(0.5, 2 * math.pi, ramp=1.0)
    dt = 1e-3
    ts = np.arange(0, 6, dt)
    xs, vs = [], []
    for t in ts:
        if abs(t - 2.0) < dt / 2:
            p.set(t, amplitude=0.8, omega=4 * math.pi)
        x, v = p(t)
        xs.append(x)
        vs.append(v)
    xs, vs = np.array(xs), np.array(vs)
    assert np.max(np.abs(np.diff(xs))) < 0.8 * 4 * math.pi * dt * 1.01  # no jump in the angle
    assert np.max(np.abs(np.diff(vs))) < 0.8 * (4 * math.pi) ** 2 * dt * 1.3  # nor in the velocity
    assert np.allclose(np.gradient(xs, dt)[100:-100], vs[100:-100], atol=2e-3)  # v is x'
    assert p.amplitude == 0.8 and max(xs[-1000:]) == pytest.approx(0.8, abs=1e-3)
    with pytest.raises(ParameterError):
        p.set(3.0, amplitude=5.0)


def test_rig_like_preset_is_documented_and_valid():
    import sim.rig_like as rl

    leg, sensors = rl.preset("rig_like")
    assert leg.J > 10 * rl.preset("paper")[0].J  # human-scale
    assert sensors.encoder_counts == 16384 and sensors.delay_ticks == 1 and sensors.torque_limit > 0
    for word in ("Winter", "14 bits", "delay", "torque limit"):
        assert word in rl.__doc__
    with pytest.raises(ParameterError):
        rl.preset("heavy")


def test_request_models_come_from_the_parameter_metadata():
    from pydantic import ValidationError

    from console.web.api import GainsUpdate, SimUpdate

    assert GainsUpdate(k_s=5).k_s == 5.0
    with pytest.raises(ValidationError) as e:
        GainsUpdate(alpha=1.0)
    err = e.value.errors()[0]
    assert err["type"] == "param_range" and err["ctx"]["allowed"] == "a finite number in (1, 1000]"
    with pytest.raises(ValidationError):
        SimUpdate(model_error=0.9)
    props = GainsUpdate.model_json_schema()["properties"]
    assert props["k_s"]["maximum"] == 2000.0 and props["lam"]["exclusiveMinimum"] == 0.5


def test_slider_ranges_stay_inside_the_allowed_interval():
    from backend.gains import Gains
    from backend.params import check_value, spec
    from console.web.view import _slider_range

    for name, md in spec(Gains):
        lo, hi, step = _slider_range(md)
        check_value("Gains", name, md, lo)
        check_value("Gains", name, md, hi)
        assert step > 0 and (hi - lo) / step <= 2000


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(shutil.which("rerun") is None, reason="rerun CLI not installed")
def test_replay_web_serves_on_loopback_and_stops_its_children(tmp_path):
    from console.recording.recorder import TrialRecorder

    rec = TrialRecorder(tmp_path / "t.rrd", trial_id="t", meta={})
    b = np.zeros(100, SAMPLE_DTYPE)
    b["tick"] = np.arange(100)
    rec.add(b)
    rec.close()
    web, grpc = _free_port(), _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "console", "replay", str(tmp_path / "t.rrd"), "--web", "--web-port", str(web), "--grpc-port", str(grpc), "--duration", "6"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        ok = False
        deadline = time.time() + 6
        while time.time() < deadline and not ok:
            try:
                ok = httpx.get(f"http://127.0.0.1:{web}/", timeout=0.5).status_code == 200
            except httpx.HTTPError:
                time.sleep(0.2)
        assert ok, "web viewer did not answer on 127.0.0.1"
        out = subprocess.run(["ss", "-ltn"], capture_output=True, text=True).stdout if shutil.which("ss") else ""
        for line in out.splitlines():
            if f":{web} " in line or f":{grpc} " in line:
                assert "127.0.0.1" in line, line
        proc.send_signal(signal.SIGTERM)  # as a service manager would stop it
        proc.wait(15)
        time.sleep(0.5)
        left = subprocess.run(["pgrep", "-f", f"--web-viewer-port {web}"], capture_output=True, text=True).stdout.strip()
        assert left == "", f"rerun left running: {left}"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
            time.sleep(0.5)  # PDEATHSIG: the viewer dies with the replay process
            left = subprocess.run(["pgrep", "-f", f"--web-viewer-port {web}"], capture_output=True, text=True).stdout.split()
            for pid in left:  # never leak a spinning viewer into the rest of the suite
                os.kill(int(pid), signal.SIGKILL)
            assert not left, f"rerun outlived a SIGKILLed replay: {left}"


def test_rig_like_plant_shows_mip_ahead_of_sac():
    """Offline, with the live console's settings: the difference is large enough to see on screen."""
    from backend.control import AccelParams
    from console.live.engine_proc import ACCEL_CUTOFF_HZ
    from sim.rig_like import RIG_LIKE_LEG, RIG_LIKE_SENSORS
    from sim.scenarios import build_engine, metrics, run_trial

    res = {}
    for ctrl in ("sac", "mip"):
        eng = build_engine(
            controller=ctrl, leg=RIG_LIKE_LEG, sensors=RIG_LIKE_SENSORS, accel=AccelParams(source="measured", cutoff_hz=ACCEL_CUTOFF_HZ)
        )
        m = metrics(run_trial(eng, 6.0))
        res[ctrl] = m
        assert eng.plant.saturated_ticks == 0
    assert res["mip"]["rmse_steady"] < 0.5 * res["sac"]["rmse_steady"]
    assert res["mip"]["tau_h_rms_steady"] < res["sac"]["tau_h_rms_steady"]


def test_heartbeats_flow_while_a_slow_command_runs():
    """The engine's command worker handles requests; heartbeats keep arriving meanwhile
    (building a two-link trial takes ~0.5 s, more than the watchdog's timeout)."""
    import multiprocessing as mp
    import threading

    from backend.telemetry import CommandClient, CommandServer

    cmd_rx, cmd_tx = mp.Pipe(duplex=False)
    rep_rx, rep_tx = mp.Pipe(duplex=False)
    beats: list[float] = []
    closed: list[str] = []

    def handler(msg):
        if msg["kind"] == "slow":
            time.sleep(0.6)
        return {"echo": msg["kind"]}

    server = CommandServer(cmd_rx, rep_tx, handler, on_heartbeat=lambda: beats.append(time.monotonic()), on_closed=closed.append)
    server.start()
    client = CommandClient(cmd_tx, rep_rx)
    stop = threading.Event()

    def beat():
        while not stop.wait(0.05):
            client.send("heartbeat")

    th = threading.Thread(target=beat, daemon=True)
    th.start()
    try:
        t0 = time.monotonic()
        assert client.call("slow", timeout=5.0)["echo"] == "slow"
        t1 = time.monotonic()
        assert client.call("fast", timeout=1.0)["echo"] == "fast"  # replies stay in order
    finally:
        stop.set()
        th.join(1.0)
    during = [b for b in beats if t0 <= b <= t1]
    assert t1 - t0 >= 0.6 and len(during) >= 8  # ~12 beats in 0.6 s at 50 ms
    assert max(np.diff([t0, *during, t1])) < 0.25
    client.close()
    server.thread.join(2.0)
    assert closed  # the console side closed: reported once the pipe is gone

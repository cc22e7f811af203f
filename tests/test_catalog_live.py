"""Live catalogue tests on the simulated plant: a trial's row is filed at start and finalised at stop
with the metrics of its .rrd; a preset round-trips through the API into the engine; a console killed
mid-trial (kill -9) leaves an ``interrupted`` row and a readable recording after a restart; a corrupt
catalogue is reported while recording goes on."""

from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from console.security import Security
from console.web.api import create_app
from console.catalog import attach
from console.recording.recorder import read_scalars
from console.live.runtime import Runtime

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]


def _wait(pred, timeout=10.0, every=0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(every)
    return pred()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    rec = tmp_path_factory.mktemp("recordings")
    with Runtime(recordings=rec) as rt:
        link = attach(rt)
        sec = Security.create(ports=(8000,))
        app = create_app(rt, security=sec)
        app.state.catalog = link
        api = TestClient(app, base_url="http://127.0.0.1:8000", headers=sec.bearer())
        assert api.post("/api/subjects", json={"code": "S01", "mass_kg": 70.0}).status_code == 201
        assert api.post("/api/sessions", json={"subject": "S01", "operator": "test"}).status_code == 201
        saved = api.post("/api/presets", json={"name": "soft", "gains": {"k_s": 60.0}})
        api.put("/api/gains", json={"k_s": 150.0})
        loaded = api.post("/api/presets/soft/load")
        applied = _wait(lambda: rt.engine_status().get("k_s", 0) < 60.5 and rt.engine_status()["k_s"], timeout=5.0)
        trial = rt.start_trial(controller="mip", source="test")
        assert link.sync()
        at_start = link.catalog.trial(trial["id"])
        time.sleep(2.2)
        rt.gains.update("test", k_d=12.0)
        rt.mark("pilot reports comfort", source="test")
        rt.set_controller("sac", source="test")
        time.sleep(1.5)
        done = rt.stop_trial(source="test")
        history = rt.history.last(done["ticks"])
        assert link.sync(30.0)
        yield {"rt": rt, "link": link, "api": api, "start": at_start, "done": done, "history": history, "saved": saved, "loaded": loaded, "applied": applied}
        link.close()


def test_row_filed_at_start(live):
    t = live["start"]
    assert t["status"] == "running" and t["id"] == live["done"]["id"]
    assert t["subject"] == "S01" and t["controller"] == "mip" and t["leg"] == "1dof" and t["pilot"] == "sine"
    assert t["plant"] == "sim" and t["predictor"] == "robust" and t["predictor_start"] == "cold"
    assert t["gains_start"]["k_s"] == 60.0 and t["gain_preset"] == "soft"
    assert t["console_pid"] == os.getpid() and t["stopped"] is None and t["metrics"] is None
    assert [f["kind"] for f in t["files"]] == ["rrd"]


def test_row_finalised_at_stop_with_the_recordings_metrics(live):
    done, link = live["done"], live["link"]
    t = link.catalog.trial(done["id"])
    assert t["status"] == "done" and t["ticks"] == done["ticks"] and t["duration"] == pytest.approx(done["ticks"] / 1000.0)
    assert t["stop_reason"] == "stopped by test" and t["controllers"] == ["mip", "sac"]
    # the figures, recomputed here from the .rrd with the recorder's own reader
    path = done["recording_summary"]["file"]
    cols = read_scalars(path, ["/angles/theta_h", "/angles/theta", "/torques/tau_h", "/state/mode"])
    (tk, th_h), (_, th), (_, tau), (_, mode) = (cols[k] for k in ("/angles/theta_h", "/angles/theta", "/torques/tau_h", "/state/mode"))
    assert len(tk) == done["ticks"]
    e = th_h - th
    assert t["rmse"] == pytest.approx(np.sqrt(np.mean(e * e)), rel=1e-9)
    assert t["tau_h_rms"] == pytest.approx(np.sqrt(np.mean(tau * tau)), rel=1e-9)
    assert t["tau_h_peak"] == pytest.approx(np.max(np.abs(tau)), rel=1e-9)
    # ... and they are the engine's, tick for tick
    h = live["history"]
    assert t["rmse"] == pytest.approx(np.sqrt(np.mean((h["theta_h"] - h["theta"]) ** 2)), rel=1e-6)
    m = t["metrics"]
    assert len(m["cycles"]) >= 2  # 1 Hz pilot, > 3.5 s
    sac = mode == 2
    assert m["by_mode"]["sac"]["ticks"] == int(sac.sum()) > 1000
    assert m["by_mode"]["sac"]["rmse"] == pytest.approx(np.sqrt(np.mean(e[sac] ** 2)), rel=1e-9)
    f = {x["kind"]: x for x in t["files"]}["rrd"]
    assert f["bytes"] == Path(path).stat().st_size and f["sha256"] == hashlib.sha256(Path(path).read_bytes()).hexdigest()
    changes = [(c["source"], c["name"], c["old"], c["new"]) for c in t["gain_changes"]]
    assert ("test", "k_d", 10.0, 12.0) in changes
    kinds = [(e["kind"], e["text"]) for e in t["events"]]
    assert ("mark", "pilot reports comfort") in kinds and ("controller", "controller mip -> sac") in kinds
    assert t["marks"][0]["text"] == "pilot reports comfort"


def test_preset_round_trips_through_the_api(live):
    api, rt = live["api"], live["rt"]
    assert live["saved"].status_code == 201 and live["saved"].json()["gains"]["k_s"] == 60.0
    assert live["saved"].json()["subject"] == "S01"  # the active session's subject
    assert live["loaded"].json()["k_s"] == 60.0 and live["applied"] == pytest.approx(60.0)
    listed = api.get("/api/presets").json()
    assert [p["name"] for p in listed] == ["soft"] and listed[0]["gains"]["alpha"] == rt.gains.current.alpha
    bad = api.post("/api/presets", json={"name": "x", "gains": {"alpha": 0.5}})
    assert bad.status_code == 422
    err = bad.json()["detail"][0]
    assert err["type"] == "param_range" and err["ctx"]["field"] == "Gains.alpha" and "(1, 1000]" in err["ctx"]["allowed"]
    assert api.get("/api/presets/nothing").status_code == 404
    assert any(e.source == "preset:soft" for e in rt.events if e.kind == "gain")


def test_history_routes(live):
    api, tid = live["api"], live["done"]["id"]
    rows = api.get("/api/trials", params={"subject": "S01", "controller": "sac"}).json()
    assert [r["id"] for r in rows] == [tid]
    assert api.get("/api/trials", params={"status": "interrupted"}).json() == []
    assert api.put(f"/api/trials/{tid}/notes", json={"notes": "good run"}).json()["notes"] == "good run"
    assert api.get(f"/api/trials/{tid}").json()["notes"] == "good run"
    s = api.get(f"/api/trials/{tid}/series", params={"points": 200}).json()
    assert 190 <= len(s["series"]["t"]) <= 200 and len(s["curves"]["cycles"]) >= 2
    cmp = api.get("/api/trials/compare", params={"a": tid, "b": tid}).json()
    assert cmp["a"]["curves"]["mean"]["theta"] == cmp["b"]["curves"]["mean"]["theta"]
    fid = api.get(f"/api/trials/{tid}").json()["files"][0]["id"]
    assert api.get(f"/api/trials/{tid}/files/{fid}").content[:4] == b"RRF2"
    paths = api.get("/openapi.json").json()["paths"]
    assert {"/api/subjects", "/api/sessions", "/api/trials", "/api/presets"} <= set(paths)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


TOKEN = "catalog-test-operator-token-0123"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _serve(rec: Path, port: int) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    auth = rec / "auth.toml"  # known tokens (docs/SECURITY.md), so the test can call the served API
    auth.write_text(f'[tokens]\noperator = "{TOKEN}"\n')
    auth.chmod(0o600)
    cmd = [sys.executable, "-m", "console", "serve", "--recordings", str(rec), "--api-port", str(port), "--viser-port", str(_free_port()), "--auth-file", str(auth)]
    return subprocess.Popen(cmd, env=env, cwd=rec, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _up(url: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stdout.read().decode(errors="replace")
        try:
            if httpx.get(url + "/api/status", headers=AUTH, timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError("console did not come up")


def test_killed_console_leaves_an_interrupted_row_and_a_readable_recording(tmp_path):
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    proc = _serve(tmp_path, port)
    try:
        _up(url, proc)
        tid = httpx.post(url + "/api/trials", headers=AUTH, json={"controller": "mip"}, timeout=20.0).json()["id"]
        assert _wait(lambda: [r["id"] for r in httpx.get(url + "/api/trials", headers=AUTH, params={"status": "running"}).json()] == [tid])
        time.sleep(2.5)  # the recorder puts the file on disk about once a second
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    port2 = _free_port()
    url2 = f"http://127.0.0.1:{port2}"
    again = _serve(tmp_path, port2)
    try:
        _up(url2, again)
        st = httpx.get(url2 + "/api/catalog", headers=AUTH).json()
        assert st["recovered"] == [tid]
        t = httpx.get(url2 + f"/api/trials/{tid}", headers=AUTH).json()
        assert t["status"] == "interrupted" and t["stop_reason"].startswith("console died")
        assert t["ticks"] > 1000 and t["rmse"] > 0 and len(t["metrics"]["cycles"]) >= 1
        listed = httpx.get(url2 + "/api/trials", headers=AUTH).json()
        assert [r["id"] for r in listed] == [tid]
        rrd = next(f["path"] for f in t["files"] if f["kind"] == "rrd")
        cols = read_scalars(rrd, ["/angles/theta"])  # salvaged if it ends mid-frame
        assert len(cols["/angles/theta"][0]) == t["ticks"]
    finally:
        again.send_signal(signal.SIGINT)
        try:
            again.wait(20)
        except subprocess.TimeoutExpired:
            again.kill()


def test_corrupt_catalogue_is_reported_and_recording_goes_on(tmp_path):
    (tmp_path / "catalog.sqlite").write_bytes(b"garbage, not a database " * 300)
    with Runtime(recordings=tmp_path) as rt:
        link = attach(rt)
        sec = Security.create(ports=(8000,))
        app = create_app(rt, security=sec)
        app.state.catalog = link
        api = TestClient(app, base_url="http://127.0.0.1:8000", headers=sec.bearer())
        assert link.catalog is None and "corrupt or not a catalogue" in link.error
        assert any(e.kind == "catalog" and "corrupt" in e.text for e in rt.events)
        r = api.get("/api/trials")
        assert r.status_code == 503 and "corrupt" in r.json()["detail"]
        assert api.get("/api/catalog").json()["ok"] is False
        rt.start_trial(controller="mip", source="test")
        time.sleep(1.5)
        done = rt.stop_trial(source="test")
        link.sync()
        assert link.dropped >= 2  # start and stop could not be filed, and say so
        cols = read_scalars(done["recording_summary"]["file"], ["/angles/theta"])
        assert len(np.unique(cols["/angles/theta"][0])) == done["ticks"] > 1000
        link.close()


def test_two_link_trial_is_filed_per_joint(live):
    rt, link = live["rt"], live["link"]
    trial = rt.start_trial(leg="two-link", controller="mip", source="test")
    time.sleep(2.5)
    done = rt.stop_trial(source="test")
    assert link.sync(30.0)
    t = link.catalog.trial(trial["id"])
    assert t["status"] == "done" and t["leg"] == "two-link" and t["pilot"] == "gait"
    path = done["recording_summary"]["file"]
    cols = read_scalars(path, ["/hip/angles/theta_h_hip", "/hip/angles/theta_hip", "/knee/angles/theta_h_knee", "/knee/angles/theta_knee", "/knee/torques/tau_h_knee"])
    for j in ("hip", "knee"):
        e = cols[f"/{j}/angles/theta_h_{j}"][1] - cols[f"/{j}/angles/theta_{j}"][1]
        assert t["metrics"]["joints"][j]["rmse"] == pytest.approx(np.sqrt(np.mean(e * e)), rel=1e-9), j
    tau_k = cols["/knee/torques/tau_h_knee"][1]
    assert t["metrics"]["joints"]["knee"]["tau_h_rms"] == pytest.approx(np.sqrt(np.mean(tau_k * tau_k)), rel=1e-9)
    assert t["rmse"] == t["metrics"]["joints"]["hip"]["rmse"]  # the top-level figures are the hip's

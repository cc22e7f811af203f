"""API contract: gains round trip, 422s naming field and range, trial lifecycle, e-stop latch, recordings.

One real runtime (engine process at 1 kHz, simulated rig-like plant) serves the module.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from console.web.api import create_app, get_runtime
from console.live.runtime import Runtime
from console.security import Security

BASE = "http://127.0.0.1:8000"


def _authed(app, sec: Security) -> TestClient:
    """A TestClient on the console's own Host with the operator's Bearer token."""
    return TestClient(app, base_url=BASE, headers=sec.bearer())


@pytest.fixture(scope="module")
def rt(tmp_path_factory):
    runtime = Runtime(recordings=tmp_path_factory.mktemp("recordings")).start()
    yield runtime
    runtime.close()


@pytest.fixture(scope="module")
def client(rt):
    sec = Security.create(ports=(8000,))
    with _authed(create_app(rt, security=sec), sec) as c:
        yield c


def _ensure_idle(client):
    if client.get("/api/trials/current").status_code == 200:
        client.post("/api/trials/current/stop")
    if client.get("/api/status").json()["fault"] is not None:
        assert client.post("/api/estop/reset").status_code == 200


def test_status_shape(client):
    st = client.get("/api/status").json()
    assert st["engine_alive"] is True
    assert st["plant"] == "sim" and st["preset"] == "rig_like"
    assert st["loop"]["rate_set_hz"] == 1000.0
    for k in ("rate_hz", "p50_us", "p99_us", "p999_us", "overruns"):
        assert k in st["loop"]
    assert st["controller"] in ("mip", "sac")


def test_openapi_lists_the_endpoints(client):
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/api/status", "/api/gains", "/api/trials", "/api/trials/current/stop", "/api/estop", "/api/estop/reset", "/api/recordings", "/api/recordings/{rec_id}"):
        assert p in paths, p
    assert client.get("/docs").status_code == 200
    schema = client.get("/openapi.json").json()["components"]["schemas"]["GainsUpdate"]["properties"]["alpha"]
    assert schema["exclusiveMinimum"] == 1.0 and schema["maximum"] == 1000.0


def test_gains_round_trip(client, rt):
    before = client.get("/api/gains").json()
    r = client.put("/api/gains", json={"k_s": 123.5, "k_d": 7.25})
    assert r.status_code == 200, r.text
    got = client.get("/api/gains").json()
    assert got["k_s"] == 123.5 and got["k_d"] == 7.25
    assert got["alpha"] == before["alpha"]  # partial update keeps the rest
    # the engine received it (its applied target; the slew finishes within 0.1 s)
    deadline = time.time() + 2
    while time.time() < deadline and rt.engine_status()["k_s"] != 123.5:
        time.sleep(0.02)
    assert rt.engine_status()["k_s"] == 123.5
    ev = [e for e in client.get("/api/events").json() if e["kind"] == "gain"][-1]
    assert ev["source"] == "api" and "k_s" in ev["text"] and "123.5" in ev["text"]


@pytest.mark.parametrize(
    "body, field, allowed",
    [
        ({"alpha": 0.5}, "alpha", "(1, 1000]"),
        ({"alpha": 1.0}, "alpha", "(1, 1000]"),
        ({"k_s": -1}, "k_s", "[0, 2000]"),
        ({"lam": 1.5}, "lam", "(0.5, 1]"),
        ({"k_d": "soft"}, "k_d", "[0, 200]"),
    ],
)
def test_gains_422_names_field_and_range(client, body, field, allowed):
    before = client.get("/api/gains").json()
    r = client.put("/api/gains", json=body)
    assert r.status_code == 422
    det = r.json()["detail"][0]
    assert det["loc"][-1] == field
    assert allowed in det["msg"], det
    assert client.get("/api/gains").json() == before  # nothing applied


def test_unknown_gain_is_422(client):
    r = client.put("/api/gains", json={"k_x": 1.0})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "k_x"


def test_sim_knobs_422_and_round_trip(client):
    r = client.put("/api/sim", json={"k_c": 5000})
    assert r.status_code == 422 and "[0, 1000]" in r.json()["detail"][0]["msg"]
    r = client.put("/api/sim", json={"k_c": 120.0})
    assert r.status_code == 200 and r.json()["k_c"] == 120.0
    client.put("/api/sim", json={"k_c": 100.0})


def test_trial_lifecycle(client, rt):
    _ensure_idle(client)
    assert client.get("/api/trials/current").status_code == 404
    assert client.post("/api/trials/current/stop").status_code == 409
    r = client.post("/api/trials", json={"controller": "mip", "plant": "sim", "pilot": "sine"})
    assert r.status_code == 201, r.text
    trial = r.json()
    assert trial["controller"] == "mip" and trial["plant"] == "sim"
    assert client.post("/api/trials", json={}).status_code == 409  # one at a time
    time.sleep(0.6)
    st = client.get("/api/status").json()
    assert st["trial"]["id"] == trial["id"] and st["trial_time"] > 0.2
    # switch controllers during the trial
    assert client.put("/api/controller", json={"controller": "sac"}).json()["controller"] == "sac"
    time.sleep(0.3)
    assert rt.history.last(1)["mode"][0] == 2
    assert client.post("/api/marks", json={"note": "switched to SAC"}).status_code == 201
    r = client.post("/api/trials/current/stop")
    assert r.status_code == 200
    done = r.json()
    assert done["id"] == trial["id"] and done["ticks"] > 500
    summ = done["recording_summary"]
    assert summ["ticks_lost"] == 0 and summ["ticks_kept"] == done["ticks"]
    assert client.get("/api/trials/current").status_code == 404
    client.put("/api/controller", json={"controller": "mip"})


def test_trial_422_on_bad_names(client):
    _ensure_idle(client)
    assert client.post("/api/trials", json={"controller": "pid"}).status_code == 422
    r = client.post("/api/trials", json={"plant": "can"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "plant"


def test_estop_latch_and_reset(client, rt):
    _ensure_idle(client)
    assert client.post("/api/trials", json={"controller": "mip"}).status_code == 201
    time.sleep(0.3)
    assert client.post("/api/estop").status_code == 200
    st = client.get("/api/status").json()
    assert st["fault"] == "estop"
    time.sleep(0.1)
    last = rt.history.last(20)
    assert (last["tau_cmd"] == 0.0).all() and (last["fault"] == 1).all()  # zero torque, latched
    assert client.post("/api/estop/reset").status_code == 409  # not while the trial runs
    assert client.post("/api/trials", json={}).status_code == 409
    client.post("/api/trials/current/stop")
    assert client.get("/api/status").json()["fault"] == "estop"  # still latched after the trial
    assert client.post("/api/trials", json={}).status_code == 409  # a latched fault blocks new trials
    assert client.post("/api/estop/reset").status_code == 200
    assert client.get("/api/status").json()["fault"] is None


def test_recordings_list_and_download(client):
    _ensure_idle(client)
    r = client.post("/api/trials", json={"controller": "sac"})
    tid = r.json()["id"]
    time.sleep(0.5)
    client.post("/api/trials/current/stop")
    recs = client.get("/api/recordings").json()
    ids = [x["id"] for x in recs]
    assert tid in ids
    r = client.get(f"/api/recordings/{tid}")
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    assert r.content[:4] == b"RRF2" and len(r.content) == [x for x in recs if x["id"] == tid][0]["bytes"]
    assert client.get("/api/recordings/nope").status_code == 404
    assert client.get("/api/recordings/..%2Fsecret").status_code == 404


def test_websocket_telemetry(client):
    _ensure_idle(client)
    number = client.post("/api/trials", json={"controller": "mip"}).json()["number"]
    try:
        with client.websocket_connect("ws://127.0.0.1:8000/api/telemetry?rate=50") as ws:
            hello = json.loads(ws.receive_text())
            assert hello["type"] == "hello"
            samples = []
            t0 = time.time()
            while len(samples) < 25 and time.time() - t0 < 5:
                m = json.loads(ws.receive_text())
                if m["type"] == "sample" and m["trial"] == number:  # not the last one of the previous trial
                    samples.append(m)
            assert len(samples) == 25
            el = samples[-1]["sent"] - samples[0]["sent"]
            assert 0.3 < el < 0.8  # ~50 Hz
            ticks = [s["tick"] for s in samples]
            assert ticks == sorted(ticks) and ticks[-1] - ticks[0] > 300  # decimated, not every tick
            client.put("/api/gains", json={"k_s": 111.0})
            t0 = time.time()
            while time.time() - t0 < 3:
                m = json.loads(ws.receive_text())
                if m["type"] == "event" and m["kind"] == "gain":
                    assert "k_s" in m["text"]
                    break
            else:
                pytest.fail("no gain event on the WebSocket")
    finally:
        client.post("/api/trials/current/stop")
        client.put("/api/gains", json={"k_s": 100.0})


def test_dependency_override():
    class Fake:
        gains = type("G", (), {"current": type("C", (), {"to_dict": staticmethod(lambda: {"k_s": 1.0})})()})()

    sec = Security.create(ports=(8000,))
    app = create_app(security=sec)
    app.dependency_overrides[get_runtime] = lambda: Fake()
    with _authed(app, sec) as c:
        assert c.get("/api/gains").json() == {"k_s": 1.0}


def test_view_follows_the_trial_without_errors(rt, client):
    """The viser view (no browser needed) draws frames and status from the running trial."""
    import socket

    from console.web.view import ConsoleView

    _ensure_idle(client)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    view = ConsoleView(rt, port=port, security=client.app.state.security).start()
    try:
        client.post("/api/trials", json={"controller": "mip"})
        time.sleep(1.0)
        assert view.frames > 10
        assert "view error" not in view.message.content
        assert "trial" in view.status_md.content and rt.trial["id"] in view.status_md.content
        client.put("/api/gains", json={"k_d": 12.0})
        time.sleep(0.1)
        assert view.sliders["k_d"].value == 12.0  # an API change moves the slider
        data = view.angle_plot.data
        assert len(data) == 4 and len(data[0]) > 20
    finally:
        client.post("/api/trials/current/stop")
        client.put("/api/gains", json={"k_d": 10.0})
        view.close()


def test_switching_mip_to_sac_mid_trial_has_no_torque_jump(client, rt):
    _ensure_idle(client)
    client.post("/api/trials", json={"controller": "mip"})
    try:
        time.sleep(2.2)  # past the first learned gait cycle: the predictor has authority
        assert client.put("/api/controller", json={"controller": "sac"}).status_code == 200
        time.sleep(0.5)
        h = rt.history.last(2500)
        h = h[h["trial"] == rt.trial["number"]]
        i = int(np.argmax(h["mode"] == 2))
        assert i > 100 and h["mode"][i - 1] == 1
        d = np.abs(np.diff(h["tau_cmd"]))
        around = d[i - 5 : i + 5].max()
        elsewhere = np.percentile(np.concatenate([d[: i - 20], d[i + 20 :]]), 99)
        assert around <= elsewhere, (around, elsewhere)  # no step beyond the command's own tick-to-tick variation
        assert np.all(h["mode"][i:] == 2)
    finally:
        client.post("/api/trials/current/stop")
        client.put("/api/controller", json={"controller": "mip"})

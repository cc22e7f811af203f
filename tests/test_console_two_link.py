"""The two-link HUALEX leg in the live console (``mipexo serve --leg two-link``).

One real runtime (engine process at 1 kHz, the simulated two-link leg walking
with the gait pilot) serves the module.  One ~3 s walking trial, started through
the API at 1.2 m/s and slowed to 0.4 m/s through ``PUT /api/sim``, with the viser
view and a WebSocket client attached, gives every test its data:

* the per-joint telemetry (ring -> history) and the .rrd keep hip and knee on
  >= 99.9 % of the ticks, values tick for tick;
* the pilot's cadence (slope of the gait phase) follows the speed set through
  the API, to the stride periods of ``sim.gait``;
* the view shows the two-link legs from the URDF, per-joint plots, the gait
  readout and a speed slider that follows the API; the 1-DOF leg is hidden.
"""

from __future__ import annotations

import json
import math
import socket
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from console.security import Security
from console.web.api import JOINT_KEYS, SAMPLE_KEYS, create_app, sample_json
from console.recording.recorder import read_scalars
from console.live.runtime import Runtime

pytestmark = pytest.mark.slow

FAST, SLOW = 1.2, 0.4  # m/s
JOINT_SIGNALS = [f"/{j}/angles/{f}_{j}" for j in ("hip", "knee") for f in ("theta_h", "theta", "theta_hat")] + [
    f"/{j}/torques/tau_h_{j}" for j in ("hip", "knee")
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cadence(h: np.ndarray) -> float:
    """Steps per minute from the pilot's gait phase (two steps per stride)."""
    ph = np.unwrap(h["gait_phase"])
    slope = np.polyfit(h["t"], ph, 1)[0]  # rad/s
    return 2.0 * 60.0 * slope / (2.0 * math.pi)


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    from console.web.view import ConsoleView

    out: dict = {}
    with Runtime(recordings=tmp_path_factory.mktemp("recordings"), leg="two-link") as rt:
        sec = Security.create(ports=(8000,))
        with TestClient(create_app(rt, security=sec), base_url="http://127.0.0.1:8000", headers=sec.bearer()) as client:
            out["status_idle"] = client.get("/api/status").json()
            out["bad"] = {
                "sine pilot": client.post("/api/trials", json={"leg": "two-link", "pilot": "sine"}),
                "speed 3": client.post("/api/trials", json={"leg": "two-link", "speed": 3.0}),
                "leg three": client.post("/api/trials", json={"leg": "three-link"}),
                "sim speed 0.1": client.put("/api/sim", json={"speed": 0.1}),
            }
            view = ConsoleView(rt, port=_free_port(), security=sec).start()
            try:
                out["shown_before"] = view.shown_leg
                r = client.post("/api/trials", json={"controller": "mip", "speed": FAST})
                out["start"] = r
                number = r.json().get("number")
                samples = []
                with client.websocket_connect("ws://127.0.0.1:8000/api/telemetry?rate=50") as ws:
                    out["hello"] = json.loads(ws.receive_text())
                    t0 = time.time()
                    while len(samples) < 10 and time.time() - t0 < 5:
                        m = json.loads(ws.receive_text())
                        if m["type"] == "sample" and m["trial"] == number:
                            samples.append(m)
                out["ws"] = samples
                time.sleep(max(0.0, 1.3 - rt.status()["trial_time"]))
                out["h_fast"] = rt.history.last(500)
                out["sim_put"] = client.put("/api/sim", json={"speed": SLOW})
                time.sleep(0.2)
                out["slider"] = float(view.sliders["speed"].value)
                time.sleep(1.4)  # the 1 s ramp, then steady
                out["h_slow"] = rt.history.last(400)
                out["status"] = client.get("/api/status").json()
                out["view"] = {
                    "shown": view.shown_leg,
                    "frames": view.frames,
                    "message": view.message.content,
                    "readout": view.two_gui.readout.content,
                    "hip_plot": view.two_gui.plots["hip"].data,
                    "knee_plot": view.two_gui.plots["knee"].data,
                    "torque_plot": view.two_gui.torque_plot.data,
                    "two_visible": view.two_legs._hips["exo"].visible,
                    "one_dof_visible": view.legs["exo"].visible,
                    "angle_plot_visible": view.angle_plot.visible,
                    "hip_wxyz": tuple(view.two_legs._hips["exo"].wxyz),
                    "knee_wxyz": tuple(view.two_legs._knees["exo"].wxyz),
                    "status_md": view.status_md.content,
                }
                r = client.post("/api/trials/current/stop")
                out["stop"] = r
                done = r.json()
                out["history"] = rt.history.last(done["ticks"])
            finally:
                view.close()
    return out


def test_bad_two_link_requests_are_422(walk):
    bad = walk["bad"]
    for name, r in bad.items():
        assert r.status_code == 422, (name, r.text)
    assert bad["sine pilot"].json()["detail"][0]["loc"][-1] == "pilot"
    assert "[0.4, 1.2]" in bad["speed 3"].json()["detail"][0]["msg"]
    assert bad["sim speed 0.1"].json()["detail"][0]["type"] == "param_range"


def test_trial_runs_the_two_link_leg(walk):
    assert walk["status_idle"]["leg"] == "two-link" and walk["status_idle"]["sim"]["model_error"] == pytest.approx(0.2)
    r = walk["start"]
    assert r.status_code == 201, r.text
    t = r.json()
    assert t["leg"] == "two-link" and t["pilot"] == "gait" and t["controller"] == "mip"
    assert t["preset"] is None  # the 1-DOF presets do not apply
    st = walk["status"]
    assert st["leg"] == "two-link" and st["fault"] is None
    assert st["loop"]["rate_hz"] > 0.0  # running; its rate is a benchmark figure (mipexo bench --live), not a test


def test_per_joint_telemetry_and_recording_keep_every_tick(walk):
    done = walk["stop"].json()
    ticks = done["ticks"]
    assert 2800 <= ticks <= 4500  # ~3 s at 1 kHz
    h = walk["history"]
    assert np.all(h["n_joints"] == 2)
    for j in ("hip", "knee"):
        for f in ("theta_h", "theta", "theta_hat", "tau_h", "tau_hat_h", "tau_c", "tau_cmd"):
            assert np.isfinite(h[f"{f}_{j}"]).mean() >= 0.999, (f, j)
    assert np.array_equal(h["theta"], h["theta_hip"])  # the 1-DOF columns carry the hip
    assert np.ptp(h["theta_knee"]) > 0.5  # the knee swings (~1 rad in gait)
    summ = done["recording_summary"]
    assert summ["ticks_lost"] == 0 and summ["ticks_kept"] == ticks
    cols = read_scalars(summ["file"], JOINT_SIGNALS + ["/gait/gait_phase", "/gait/speed", "/state/phi"])
    for entity in JOINT_SIGNALS:
        tk, y = cols[entity]
        unique = np.unique(tk)
        assert len(unique) / ticks >= 0.999, entity
        assert unique[0] == 0 and unique[-1] == ticks - 1
    tk, y = cols["/knee/angles/theta_knee"]
    sel = np.isin(h["tick"], tk)
    assert np.allclose(np.interp(h["tick"][sel], tk, y), h["theta_knee"][sel])  # the engine's values
    speeds = cols["/gait/speed"][1]
    assert speeds[0] == pytest.approx(FAST) and speeds[-1] == pytest.approx(SLOW)


def test_recording_has_two_link_legs_and_blueprint(walk):
    import warnings

    from rerun.chunk import RrdReader

    path = walk["stop"].json()["recording_summary"]["file"]
    seen: dict[str, int] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = RrdReader(path)
        for ch in reader.stream():
            seen[ch.entity_path] = seen.get(ch.entity_path, 0) + ch.num_rows
        assert list(reader.blueprints())
    for leg in ("pilot", "exo", "pred"):
        assert seen.get(f"/legs/{leg}", 0) >= 100 and seen.get(f"/legs/{leg}/knee", 0) >= 100
    assert seen.get("/gains/speed", 0) >= 2  # initial value + the API change
    assert "/angles" not in seen  # the hip is in /hip/angles, not twice


def test_websocket_samples_carry_both_joints(walk):
    assert walk["hello"]["fields"] == list(SAMPLE_KEYS)
    assert set(walk["hello"]["joint_fields"]) == set(JOINT_KEYS)
    samples = walk["ws"]
    assert len(samples) == 10
    for s in samples:
        assert s["n_joints"] == 2
        for k in ("theta_h_hip", "theta_hip", "theta_hat_hip", "tau_h_hip", "theta_h_knee", "theta_knee", "theta_hat_knee", "tau_h_knee", "gait_phase", "stance", "speed"):
            assert s[k] is not None, k
        assert s["theta"] == s["theta_hip"]
        assert s["speed"] == pytest.approx(FAST)


def test_one_dof_samples_keep_their_keys():
    from backend.telemetry import ONE_DOF_TAIL, SAMPLE_DTYPE

    base = (7, 1.0, *([0.5] * 15), 3, 1, 2, 1e-5)
    rec = np.array([base + ONE_DOF_TAIL], dtype=SAMPLE_DTYPE)[0]
    assert tuple(sample_json(rec)) == SAMPLE_KEYS
    assert math.isnan(rec["theta_hip"]) and rec["n_joints"] == 1


def test_speed_through_the_api_changes_the_cadence(walk):
    from sim.gait import cadence_for_speed

    assert walk["sim_put"].status_code == 200 and walk["sim_put"].json()["speed"] == SLOW
    fast, slow = _cadence(walk["h_fast"]), _cadence(walk["h_slow"])
    assert fast == pytest.approx(cadence_for_speed(FAST), rel=0.01)
    assert slow == pytest.approx(cadence_for_speed(SLOW), rel=0.01)
    assert fast / slow > 1.7  # 114 vs 60 steps/min
    assert np.all(walk["h_slow"]["speed"] == SLOW)


def test_view_draws_the_two_link_legs_plots_and_slider(walk):
    assert walk["shown_before"] == "two-link"  # a --leg two-link console shows the two-link leg from the start
    v = walk["view"]
    assert v["shown"] == "two-link" and "view error" not in v["message"]
    assert v["frames"] > 20
    assert v["two_visible"] is True and v["one_dof_visible"] is False and v["angle_plot_visible"] is False
    for plot in ("hip_plot", "knee_plot"):
        data = v[plot]
        assert len(data) == 4 and len(data[0]) > 20 and np.isfinite(np.asarray(data[2], dtype=float)).all()
    assert len(v["torque_plot"]) == 3
    assert "% of the cycle" in v["readout"] and ("stance" in v["readout"] or "swing" in v["readout"])
    assert v["hip_wxyz"] != (1.0, 0.0, 0.0, 0.0) and v["knee_wxyz"] != (1.0, 0.0, 0.0, 0.0)  # posed
    assert walk["slider"] == pytest.approx(SLOW)  # an API change moves the walking-speed slider
    assert "two-link" in v["status_md"]

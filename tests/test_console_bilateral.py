"""Both legs in the live console (``mipexo serve --leg bilateral``): four joints from one leg description.

Nothing in the console is written for the bilateral leg: its entry in the leg
registry (``sim.legs``) and its generated URDF are all there is.  One real
runtime (engine process at 1 kHz) walks both legs for ~2.5 s with the viser
view and a WebSocket client attached, and every test reads that trial:

* the engine runs the four joints, the right leg half a gait cycle behind the left;
* the ring, the WebSocket and the recording carry ``<field>_<joint>`` for
  ``left_hip, left_knee, right_hip, right_knee``, tick for tick;
* the view draws both legs from the URDF, posed, and plots every joint.
"""

from __future__ import annotations

import json
import socket
import time
import warnings

import numpy as np
import pytest
from fastapi.testclient import TestClient

from console.live.runtime import Runtime
from console.recording.recorder import read_scalars
from console.security import Security
from console.web.api import create_app
from sim.legs import leg_spec

pytestmark = pytest.mark.slow

JOINTS = leg_spec("bilateral").joints
SIGNALS = [f"/{j}/angles/{f}_{j}" for j in JOINTS for f in ("theta_h", "theta", "theta_hat")] + [f"/{j}/torques/tau_h_{j}" for j in JOINTS]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    from console.web.view import ConsoleView

    out: dict = {}
    with Runtime(recordings=tmp_path_factory.mktemp("recordings"), leg="bilateral") as rt:
        sec = Security.create(ports=(8000,))
        with TestClient(create_app(rt, security=sec), base_url="http://127.0.0.1:8000", headers=sec.bearer()) as client:
            out["idle"] = client.get("/api/status").json()
            out["bad_pilot"] = client.post("/api/trials", json={"leg": "bilateral", "pilot": "sine"})
            view = ConsoleView(rt, port=_free_port(), security=sec).start()
            try:
                r = client.post("/api/trials", json={"controller": "mip"})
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
                time.sleep(max(0.0, 2.5 - rt.status()["trial_time"]))
                legs, gui = view.walk_legs["bilateral"], view.walk_gui["bilateral"]
                out["view"] = {
                    "shown": view.shown_leg,
                    "message": view.message.content,
                    "posed": [tuple(hips["exo"].wxyz) for _, hips, _ in legs.chains] + [tuple(knees["exo"].wxyz) for _, _, knees in legs.chains],
                    "visible": [hips["exo"].visible for _, hips, _ in legs.chains],
                    "two_link_visible": view.walk_legs["two-link"]._hips["exo"].visible,
                    "plots": {j: gui.plots[j].data for j in JOINTS},
                    "torque_plot": gui.torque_plot.data,
                }
                r = client.post("/api/trials/current/stop")
                out["stop"] = r.json()
                out["history"] = rt.history.last(out["stop"]["ticks"])
            finally:
                view.close()
    return out


def test_trial_runs_four_joints_half_a_cycle_apart(walk):
    assert walk["idle"]["leg"] == "bilateral"
    assert walk["bad_pilot"].status_code == 422
    assert walk["start"].status_code == 201 and walk["start"].json()["pilot"] == "gait"
    h = walk["history"]
    assert np.all(h["n_joints"] == 4)
    for j in JOINTS:
        for f in ("theta_h", "theta", "theta_hat", "tau_h", "tau_hat_h", "tau_c", "tau_cmd"):
            assert np.isfinite(h[f"{f}_{j}"]).mean() >= 0.999, (f, j)
    assert np.all(np.isnan(h["theta_hip"]))  # the two-link leg's columns stay empty
    # the right leg is the left one half a stride later: its hip trails the left hip's pattern
    from sim.gait import GaitParams, GaitPilot

    pilot = GaitPilot(GaitParams())
    t = h["t"][::50]
    right = np.array([pilot.sample(x, np.pi)[0] for x in t])
    assert np.allclose(h["theta_h_right_hip"][::50], right, atol=1e-9)
    assert np.ptp(h["theta_left_knee"]) > 0.5 and np.ptp(h["theta_right_knee"]) > 0.5
    # exoskeleton follows the pilot on every joint
    for j in JOINTS:
        assert np.sqrt(np.mean((h[f"theta_h_{j}"] - h[f"theta_{j}"]) ** 2)) < 0.05, j


def test_websocket_samples_carry_the_four_joints(walk):
    assert walk["hello"]["legs"]["bilateral"][-3:] == ["gait_phase", "stance", "speed"]
    assert len(walk["ws"]) == 10
    for s in walk["ws"]:
        assert s["n_joints"] == 4
        for j in JOINTS:
            for f in ("theta_h", "theta", "theta_hat", "tau_h"):
                assert s[f"{f}_{j}"] is not None, (f, j)
        assert "theta_hip" not in s  # keys of its own leg only
        assert s["theta"] == s["theta_left_hip"]


def test_recording_keeps_every_joint_and_both_legs(walk):
    from rerun.chunk import RrdReader

    summ = walk["stop"]["recording_summary"]
    ticks = walk["stop"]["ticks"]
    assert summ["ticks_lost"] == 0 and summ["ticks_kept"] == ticks
    cols = read_scalars(summ["file"], SIGNALS + ["/gait/authority_right_knee"])
    for e in SIGNALS:
        tk, _ = cols[e]
        assert len(np.unique(tk)) / ticks >= 0.999, e
    h = walk["history"]
    tk, y = cols["/right_knee/angles/theta_right_knee"]
    sel = np.isin(h["tick"], tk)
    assert np.allclose(np.interp(h["tick"][sel], tk, y), h["theta_right_knee"][sel])
    seen: dict[str, int] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = RrdReader(summ["file"])
        for ch in reader.stream():
            seen[ch.entity_path] = seen.get(ch.entity_path, 0) + ch.num_rows
        assert list(reader.blueprints())
    for side in ("left", "right"):
        for leg in ("pilot", "exo", "pred"):
            assert seen.get(f"/legs/{side}/{leg}", 0) >= 50 and seen.get(f"/legs/{side}/{leg}/knee", 0) >= 50


def test_view_draws_and_plots_both_legs(walk):
    v = walk["view"]
    assert v["shown"] == "bilateral" and "view error" not in v["message"]
    assert all(v["visible"]) and v["two_link_visible"] is False
    assert all(q != (1.0, 0.0, 0.0, 0.0) for q in v["posed"])  # all four joints posed
    for j, data in v["plots"].items():
        assert len(data) == 4 and len(data[0]) > 20 and np.isfinite(np.asarray(data[2], dtype=float)).all(), j
    assert len(v["torque_plot"]) == 5  # t + four joints

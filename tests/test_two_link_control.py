"""SAC (eq. 11) and MIP (eq. 12) on the two-link HUALEX leg: the controller, the shared-phase
predictor, the simulate/reproduce commands and the Table 2 ordering (MIP < SAC per joint, every speed)."""

from __future__ import annotations

import argparse
import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest

from backend.control import AccelParams
from backend.control.two_link import TwoJointPredictor, TwoLinkController, sac_torque
from backend.control.two_link_model import TwoLinkParams, forward_dynamics, joint_terms, to_paper
from backend.gains import Gains
from backend.types import PlantState, Prediction

ROOT = Path(__file__).resolve().parent.parent


def test_backend_two_link_modules_import_no_sim_or_ui():
    banned = ("sim", "console", "viser", "rerun", "fastapi", "uvicorn")
    for f in ("backend/control/two_link.py", "backend/control/two_link_model.py"):
        tree = ast.parse((ROOT / f).read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            for n in names:
                assert n.split(".")[0] not in banned, f"{f} imports {n}"


def test_sac_holds_the_leg_against_gravity_at_rest():
    p = TwoLinkParams()
    x = np.array([0.4, 0.7])
    tau = sac_torque(x, np.zeros(2), np.zeros(2), p, alpha=100.0)
    assert tau == pytest.approx(joint_terms(x, np.zeros(2), p)[2])


def _state(x, dx, tau_h):
    return PlantState(t=0.0, theta=np.asarray(x, float), dtheta=np.asarray(dx, float), tau_h=np.asarray(tau_h, float))


def test_implicit_acceleration_is_the_plants_response_to_the_command():
    """The closed-form x'' of eq. 11 equals the true plant's acceleration under the torque it yields."""
    plant = TwoLinkParams()
    model = plant.scaled(0.8)
    ctrl = TwoLinkController(model, mode="mip", accel=AccelParams(source="implicit"), gravity_model=plant, plant=plant)
    gains = Gains(alpha=100.0)
    x, dx, tau_h = np.array([0.3, 0.9]), np.array([1.2, -2.0]), np.array([1.5, -0.7])
    pred = Prediction(phi=0.0, omega=1.0, theta_hat=x + [0.01, -0.02], dtheta_hat=dx + [0.1, 0.05], authority=np.ones(2))
    cmd = ctrl.step(_state(x, dx, tau_h), pred, gains)
    # the plant: M x'' + C + G + B x' = tau_cmd + tau_h (joint coordinates; via paper coordinates)
    q, dq = to_paper(x, dx)
    S = np.diag([1.0, -1.0])
    ddq = forward_dynamics(q, dq, S @ (cmd.tau + tau_h), plant)
    ddx = S @ ddq
    c = 1.0 - 1.0 / gains.alpha
    M_hat, C_hat, _ = joint_terms(x, dx, model)
    G = joint_terms(x, dx, plant)[2]
    expected_tau_c = G + c * (M_hat @ ddx + C_hat + np.array([model.B1, model.B2]) * dx)
    assert cmd.tau_c == pytest.approx(expected_tau_c, rel=1e-9, abs=1e-9)
    assert cmd.tau == pytest.approx(cmd.tau_c + cmd.tau_hat_h)
    assert cmd.tau_hat_h == pytest.approx(100.0 * np.array([0.01, -0.02]) + 10.0 * np.array([0.1, 0.05]))


def test_sac_mode_has_no_predictor_torque():
    p = TwoLinkParams()
    ctrl = TwoLinkController(p, mode="sac")
    pred = Prediction(phi=0.0, omega=1.0, theta_hat=np.array([1.0, 1.0]), dtheta_hat=np.zeros(2), authority=np.ones(2))
    cmd = ctrl.step(_state([0.0, 0.0], [0.0, 0.0], [0.0, 0.0]), pred, Gains())
    assert cmd.tau_hat_h == pytest.approx(np.zeros(2))


def test_two_dmps_share_one_oscillator_phase():
    pattern = np.stack([0.3 * np.sin(np.linspace(0, 2 * np.pi, 64, endpoint=False)), 0.5 + 0.4 * np.cos(np.linspace(0, 2 * np.pi, 64, endpoint=False))])
    pred = TwoJointPredictor(dt=1e-3, pretrain=(pattern, 1.0))
    gains = Gains()
    hip, knee = pred.joints
    for k in range(700):
        s = PlantState(t=k * 1e-3, theta=np.zeros(2), dtheta=np.zeros(2), tau_h=np.zeros(2), gait_event=1 if k in (0, 500) else 0)
        out = pred.step(s, 1e-3, gains)
    assert knee.osc.phi == hip.osc.phi == out.phi
    # the shared oscillator advanced once per tick: 0.2 s after the event at t = 0.5 s, period now 0.5 s
    assert out.phi == pytest.approx(2 * math.pi * 0.199 / 0.5, abs=2e-2)
    assert out.theta_hat.shape == (2,) and np.asarray(out.authority).shape == (2,)


def test_pretrained_dmps_reproduce_the_gait_pattern():
    from sim.two_link import build_two_link_engine

    eng = build_two_link_engine(controller="mip", speed=1.0)
    pred = eng.predictor
    T = eng.plant.pilot.period()
    gains = Gains()
    pred.reset()
    errs = []
    for k in range(int(T / 1e-3)):
        t = k * 1e-3
        xh, _ = eng.plant.pilot(t)
        s = PlantState(t=t, theta=xh, dtheta=np.zeros(2), tau_h=np.zeros(2), gait_event=1 if k == 0 else 0)
        out = pred.step(s, 1e-3, gains)
        errs.append(np.abs(out.theta_hat - xh))
    assert np.max(errs) < math.radians(1.5)  # the DMPs learned the normal-walking curves


def test_simulate_two_link_writes_per_joint_csv_and_sidecar(tmp_path):
    from console.commands.two_link import simulate_two_link

    path = tmp_path / "walk.csv"
    args = argparse.Namespace(leg="two-link", pilot="gait", speed=0.8, csv=str(path), duration=1.0, controller="mip", model_error=0.2, accel="measured", rate=1000.0)
    assert simulate_two_link(args) == 0
    header = path.read_text().splitlines()[0].split(",")
    for j in ("hip", "knee"):
        for f in ("theta_h", "theta", "theta_hat", "tau_h"):
            assert f"{f}_{j}" in header
    assert header[0] == "t"
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (1001, len(header)) and np.all(np.isfinite(data))
    side = json.loads(Path(str(path) + ".json").read_text())
    assert side["leg"] == "two-link" and side["plant"]["pilot"]["speed"] == 0.8 and side["model_error"] == 0.2
    assert side["plant"]["leg"]["m1"] == TwoLinkParams().m1
    bad = argparse.Namespace(**{**vars(args), "speed": 9.0})
    assert simulate_two_link(bad) == 2


@pytest.fixture(scope="module")
def study():
    from console.commands.two_link import hualex_study

    return hualex_study(cycles=8, jobs=2)


def test_mip_beats_sac_for_hip_and_knee_at_every_speed(study):
    assert [r["speed"] for r in study["rows"]] == [0.4, 0.6, 0.8, 1.0, 1.2]
    for r in study["rows"]:
        for j in ("hip", "knee"):
            s, m = r["sac"][j], r["mip"][j]
            assert r["sac"]["fault"] is None and r["mip"]["fault"] is None
            assert m["rmse"] < s["rmse"], (r["speed"], j)
            assert m["tau_h_rms"] < s["tau_h_rms"], (r["speed"], j)
            assert m["rmse_steady"] < s["rmse_steady"], (r["speed"], j)
            assert m["tau_h_rms_steady"] < s["tau_h_rms_steady"], (r["speed"], j)
    assert study["mip_better_everywhere"]


def test_study_reports_the_trend_against_speed(study):
    from console.commands.two_link import hualex_report

    # faster walking, faster cycles: SAC's whole-run hip error grows with speed (Table 2's trend)
    assert study["trend"]["sac"]["hip"]["rmse_per_m_per_s"] > 0
    text = hualex_report(study)
    assert "Trend against speed" in text and "every speed: yes" in text
    cad = [r["cadence_steps_per_min"] for r in study["rows"]]
    assert cad == sorted(cad)

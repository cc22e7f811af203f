"""A leg is data: the registry (sim.legs) drives the plant, the log, the metrics and the CLI for every leg.

The bilateral leg (both legs' hip and knee, four joints) has no code of its own:
these tests check that its description alone gives a consistent simulation
(passive energy, the right leg half a gait cycle behind, MIP below SAC on every
joint) and the same files as the other legs.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from backend.assets import asset_path
from console.web.legs_view import read_chains
from sim.legs import ALL_JOINTS, LEG_NAMES, LEGS, leg_spec
from sim.log import TrialLog, joint_columns
from sim.metrics import metrics
from sim.scenarios import build_engine, run_trial


def test_registry_describes_every_leg_and_its_urdf():
    assert LEG_NAMES == ("1dof", "two-link", "bilateral")
    assert leg_spec("bilateral").joints == ("left_hip", "left_knee", "right_hip", "right_knee")
    assert ALL_JOINTS == ("hip", "knee", "left_hip", "left_knee", "right_hip", "right_knee")
    for spec in LEGS.values():
        path = asset_path("urdf", spec.urdf)
        if spec.n_joints > 1:
            chains = read_chains(path)
            assert 2 * len(chains) == spec.n_joints
            assert [pre + j for pre, _ in chains for j in ("hip", "knee")] == list(spec.joints)
    with pytest.raises(Exception, match="leg"):
        leg_spec("three-link")


def test_the_bilateral_urdf_is_generated_from_the_parameters():
    from sim.urdf import bilateral_urdf

    assert asset_path("urdf", "legs_bilateral.urdf").read_text() == bilateral_urdf()
    chains = dict(read_chains(asset_path("urdf", "legs_bilateral.urdf")))
    assert chains["left_"].hip_origin == pytest.approx((0.0, 0.1, 0.0)) and chains["right_"].hip_origin == pytest.approx((0.0, -0.1, 0.0))


def test_bilateral_plant_passive_frictionless_chains_conserve_energy():
    """No coupling, no friction: the one plant on two chains is two free pendulums; RK4 at 1 kHz keeps E to 1e-6."""
    from backend.control.two_link_model import TwoLinkParams
    from backend.types import Command
    from sim.dynamics import BILATERAL
    from sim.plant import SimPlant

    p = TwoLinkParams().replace(B1=0.0, B2=0.0, k_c=0.0, k_b=0.0)
    plant = SimPlant(leg=p, dynamics=BILATERAL)
    plant.start()
    plant.write(Command(tau=np.zeros(4)))
    E0 = plant.energy()
    worst = 0.0
    for k in range(1, 5001):
        plant.read(k * 1e-3, 1e-3)
        worst = max(worst, abs(plant.energy() - E0) / E0)
    assert worst < 1e-6


@pytest.fixture(scope="module")
def runs():
    out = {}
    for c in ("sac", "mip"):
        eng = build_engine(leg="bilateral", controller=c)
        log = run_trial(eng, eng.plant.pilot.duration(6))
        out[c] = (eng, log, metrics(log))
    return out


def test_bilateral_log_and_metrics_are_per_joint(runs):
    eng, log, m = runs["mip"]
    assert eng.safety.fault is None
    assert isinstance(log, TrialLog) and log.joints == leg_spec("bilateral").joints
    assert m["cycles"] >= 5 and set(m) >= set(log.joints)
    cols = log.columns()
    assert set(joint_columns(log.joints)) <= set(cols)
    # the right hip is the left hip half a stride later (the pilot), and the exoskeleton follows both
    left, right = cols["theta_h_left_hip"], cols["theta_h_right_hip"]
    period = eng.plant.pilot.period()
    lag = int(round(0.5 * period / eng.dt))
    assert np.max(np.abs(right[:-lag] - left[lag:])) < 2e-3  # constant speed: a pure shift (to the grid)


def test_mip_beats_sac_on_every_joint_of_both_legs(runs):
    sac, mip = runs["sac"][2], runs["mip"][2]
    for j in leg_spec("bilateral").joints:
        assert mip[j]["steady"]["rmse"] < 0.8 * sac[j]["steady"]["rmse"], j
        assert mip[j]["steady"]["tau_h_rms"] < sac[j]["steady"]["tau_h_rms"], j


def test_simulate_bilateral_writes_per_joint_csv(tmp_path):
    from console.cli import main

    csv, rrd = tmp_path / "b.csv", tmp_path / "b.rrd"
    assert main(["simulate", "--leg", "bilateral", "--pilot", "gait", "--cycles", "2", "--csv", str(csv), "--rrd", str(rrd)]) == 0
    head = csv.read_text().splitlines()[0].split(",")
    for j in leg_spec("bilateral").joints:
        assert f"theta_h_{j}" in head and f"tau_h_{j}" in head
    side = json.loads((tmp_path / "b.csv.json").read_text())
    assert side["leg"] == "bilateral" and side["joints"] == list(leg_spec("bilateral").joints)
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape[1] == len(head) and math.isclose(data[-1, 0], side["duration"], abs_tol=2e-3)
    import warnings

    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for ch in RrdReader(str(rrd)).stream():
            rows[ch.entity_path] = rows.get(ch.entity_path, 0) + ch.num_rows
    for j in leg_spec("bilateral").joints:  # every tick of every joint in the offline recording
        assert rows[f"/{j}/angles/theta_{j}"] == len(data), j

"""Controllers against the simulated leg, validation, safety, the CLI contract."""

import csv
import json
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

from backend.control import AccelParams, DmpParams, LegModel, MipController, PredictorParams
from backend.gains import Gains, GainStore
from backend.params import ParameterError
from backend.safety import Safety, SafetyLimits
from backend.types import Command, PlantState
from sim.scenarios import TABLE1, build_engine, metrics, run_trial

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def table1():
    from console.commands.reproduce import reproduce

    return reproduce("measured", jobs=2)


def test_mip_beats_sac_on_every_table1_condition(table1):
    for cond in table1["conditions"]:
        sac, mip = cond["results"]["sac"], cond["results"]["mip"]
        assert mip["rmse"] < sac["rmse"], cond["name"]
        assert mip["tau_h_rms"] < sac["tau_h_rms"], cond["name"]
        assert sac["fault"] is None and mip["fault"] is None


def test_mip_steady_state_is_over_10x_better_than_sac_on_sine(table1):
    for cond in table1["conditions"]:
        if cond["pilot"] != "sine":
            continue
        r = cond["results"]
        assert r["sac"]["rmse_steady"] / r["mip"]["rmse_steady"] >= 10.0, cond["name"]


def test_mip_never_makes_the_pilot_push_much_harder_than_sac_at_pattern_switches(table1):
    multi = next(c for c in table1["conditions"] if c["pilot"] == "multi")
    sac, mip = multi["results"]["sac"]["cycles"], multi["results"]["mip"]["cycles"]
    assert len(sac) == len(mip) == 9
    for a, b in zip(sac, mip):
        assert b["tau_h_peak"] <= 1.5 * a["tau_h_peak"], a["start"]


def test_reproduce_json_has_the_contracted_keys(table1):
    keys = {"rmse", "mae", "mse", "nmse", "tau_h_rms", "tau_h_peak", "rmse_steady", "cycles"}
    assert [c["name"] for c in table1["conditions"]] == [c.name for c in TABLE1]
    for c in table1["conditions"]:
        assert set(c) >= {"name", "model_error", "pilot", "results", "paper"}
        assert set(c["results"]) == {"sac", "mip_paper", "mip"}
        assert set(c["paper"]) == {"mip", "sac"}
        for r in c["results"].values():
            assert keys <= set(r)
            assert all({"rmse", "tau_h_peak"} <= set(cy) for cy in r["cycles"])
            assert 0 < r["nmse"] and r["mse"] == pytest.approx(r["rmse"] ** 2)


def test_more_model_error_hurts_sac_more_than_mip(table1):
    by = {c["name"]: c["results"] for c in table1["conditions"]}
    exact, err20 = by["exact model, sine"], by["20% model error, sine"]
    sac_growth = err20["sac"]["rmse_steady"] / exact["sac"]["rmse_steady"]
    assert sac_growth > 10  # J_e = J - c J_hat grows ~20x
    assert err20["mip"]["rmse_steady"] < err20["sac"]["rmse_steady"] / 10


@pytest.mark.parametrize(
    "make,field,allowed",
    [
        (lambda: Gains(alpha=1.0), "Gains.alpha", "(1, 1000]"),
        (lambda: Gains(alpha=0.5), "Gains.alpha", "(1, 1000]"),
        (lambda: Gains(k_s=-1.0), "Gains.k_s", "[0, 2000]"),
        (lambda: Gains(k_d=float("nan")), "Gains.k_d", "[0, 200]"),
        (lambda: Gains(alpha="100"), "Gains.alpha", "(1, 1000]"),
        (lambda: Gains(lam=1.5), "Gains.lam", "(0.5, 1]"),
        (lambda: DmpParams(n_kernels=2.5), "DmpParams.n_kernels", "[2, 500]"),
        (lambda: DmpParams(beta=0.0), "DmpParams.beta", "(0, 1000]"),
        (lambda: PredictorParams(mode="magic"), "PredictorParams.mode", "'ilc'"),
        (lambda: LegModel.with_error(1.0, 1.0, 1.0, 1.2), "model_error", "[0, 1)"),
        (lambda: AccelParams(source="psychic"), "AccelParams.source", "'measured'"),
        (lambda: SafetyLimits(position_min=1.0, position_max=0.5), "SafetyLimits.position_min", "below position_max"),
        (lambda: Gains().replace(k_z=3.0), "Gains.k_z", "a known field"),
    ],
)
def test_bad_parameters_are_refused_with_a_named_error(make, field, allowed):
    with pytest.raises(ParameterError) as info:
        make()
    assert info.value.field == field
    assert allowed in str(info.value)


def test_gain_store_logs_changes_and_rejects_atomically():
    store = GainStore()
    log = store.update("api", k_s=50.0, alpha=20.0)
    assert {(c.name, c.old, c.new, c.source) for c in log} == {("k_s", 100.0, 50.0, "api"), ("alpha", 100.0, 20.0, "api")}
    with pytest.raises(ParameterError):
        store.update("slider", k_s=10.0, alpha=1.0)
    assert store.current.k_s == 50.0  # nothing of the bad update applied


def test_engine_slews_gain_changes_without_a_torque_step():
    eng = build_engine(controller="mip")
    eng.slew_time = 0.1
    log = run_trial(eng, 0.5)
    base = np.max(np.abs(np.diff(log.column("tau_cmd"))))
    eng = build_engine(controller="mip")
    eng.slew_time = 0.1
    steps = []

    def change(i):
        if i == 200:
            eng.store.update("test", k_s=300.0)

    eng.sink = lambda s, p, c, f: steps.append(c.tau)
    eng.start()
    for i in range(500):
        change(i)
        eng.tick()
    assert eng._gains.k_s == 300.0
    assert np.max(np.abs(np.diff(steps))) < 3 * base + 1e-3


def test_switching_mip_to_sac_mid_trial_has_no_torque_jump():
    eng = build_engine(controller="mip")
    taus = []
    eng.sink = lambda s, p, c, f: taus.append(c.tau_hat_h)
    eng.start()
    for i in range(3000):
        if i == 2500:
            eng.controller.set_mode("sac")
        eng.tick()
    d = np.abs(np.diff(taus))
    assert np.max(d[2490:]) <= 2 * np.max(d[2000:2490]) + 1e-4
    assert taus[-1] == 0.0


def test_estop_latches_zero_torque_until_reset():
    eng = build_engine(controller="mip")
    eng.start()
    for _ in range(100):
        eng.tick()
    eng.safety.estop()
    cmds = [eng.tick() for _ in range(50)]
    assert eng.safety.fault == "estop"
    assert all(c.tau == 0.0 and not c.enable for c in cmds)
    eng.safety.reset()
    assert eng.tick().enable


def test_controller_exception_ends_in_safe_state_without_raising():
    eng = build_engine(controller="mip")
    eng.start()
    eng.tick()

    def boom(*a):
        raise RuntimeError("bug")

    eng.controller.step = boom
    cmd = eng.tick()
    assert cmd.tau == 0.0 and not cmd.enable
    assert eng.safety.fault == "controller_error"
    assert "bug" in eng.safety.fault_detail


def test_nonfinite_torque_and_velocity_limits_trip():
    s = Safety(SafetyLimits(velocity_max=5.0))
    ok = PlantState(t=0.0, theta=0.1, dtheta=1.0)
    assert s.check(ok, Command(tau=1.0)).tau == 1.0
    assert s.check(ok, Command(tau=float("nan"))).tau == 0.0
    assert s.fault == "nonfinite"
    s.reset()
    assert s.check(PlantState(t=0.0, theta=0.1, dtheta=6.0), Command(tau=1.0)).tau == 0.0
    assert s.fault == "velocity_limit"


def test_torque_saturation_is_counted_not_silent():
    s = Safety(SafetyLimits(torque_max=2.0))
    out = s.check(PlantState(t=0.0, theta=0.0, dtheta=0.0), Command(tau=5.0))
    assert out.tau == 2.0 and s.saturated_ticks == 1


def test_implicit_accel_refused_without_plant_parameters():
    with pytest.raises(ParameterError, match="accel.source"):
        MipController(LegModel(), accel=AccelParams(source="implicit"))


def test_simulate_cli_writes_csv_and_sidecar(tmp_path):
    out = tmp_path / "run.csv"
    r = subprocess.run(
        [sys.executable, "-m", "console", "simulate", "--controller", "mip", "--pilot", "sine", "--model-error", "0.1", "--duration", "2", "--csv", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    with out.open() as f:
        rows = list(csv.reader(f))
    header = rows[0]
    for col in "t,theta_h,dtheta_h,theta,dtheta,theta_hat,dtheta_hat,tau_h,tau_hat_h,tau_c,tau_cmd".split(","):
        assert col in header
    assert len(rows) - 1 == 2001
    data = np.array(rows[1:], dtype=float)
    assert np.allclose(np.diff(data[:, 0]), 1e-3)
    side = json.loads((tmp_path / "run.csv.json").read_text())
    assert side["model_error"] == 0.1
    assert side["gains"]["alpha"] == 100.0
    assert side["plant"]["leg"]["k_c"] == 100.0 and side["plant"]["leg"]["k_b"] == 10.0
    assert side["accel"]["source"] == "measured"
    assert side["model"]["J_hat"] == pytest.approx(0.9 * side["plant"]["leg"]["J"])


def test_simulate_cli_rejects_bad_model_error_by_name(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "console", "simulate", "--model-error", "1.5", "--csv", str(tmp_path / "x.csv")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2
    assert "model_error" in r.stderr and "[0, 1)" in r.stderr


def test_backend_imports_no_ui_or_sim():
    bad = re.compile(r"^\s*(import|from)\s+(viser|rerun|fastapi|uvicorn|console|sim)\b", re.M)
    offenders = [str(p) for p in (ROOT / "backend").rglob("*.py") if bad.search(p.read_text())]
    assert offenders == []


def test_every_parameter_can_be_overridden_and_is_written_out():
    from sim.scenarios import parse_overrides

    o = parse_overrides(["leg.J=0.05", "gains.alpha=50", "predictor.gate=false", "sensors.delay_ticks=1"])
    assert o["leg"].J == 0.05 and o["gains"].alpha == 50.0 and o["predictor"].gate is False and o["sensors"].delay_ticks == 1
    with pytest.raises(ParameterError, match="Gains.alpha"):
        parse_overrides(["gains.alpha=1"])
    with pytest.raises(ParameterError, match="LegParams.Q"):
        parse_overrides(["leg.Q=1"])
    with pytest.raises(ParameterError, match="SensorParams.delay_ticks"):
        parse_overrides(["sensors.delay_ticks=abc"])


def test_gate_protects_the_pilot_even_when_learning_from_a_switch_cycle():
    """Defence in depth: without the 'skip the switch cycle' rule the (distorted) learned
    pattern must still never make the pilot push harder than under SAC."""
    res = {}
    for ctrl in ("sac", "mip"):
        eng = build_engine(controller=ctrl, pilot="multi", predictor=PredictorParams(switch_period_change=1.0))
        res[ctrl] = metrics(run_trial(eng, TABLE1[1].duration))["cycles"]
    for a, b in zip(res["sac"], res["mip"]):
        assert b["tau_h_peak"] <= 1.5 * a["tau_h_peak"], a["start"]

"""The robust predictor, eq. 6 term by term, the measured-acceleration SAC loop, and bars a broken predictor fails."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from backend.control import LegModel, MipController, PredictorParams
from backend.control.phase import PhaseEstimator, PhaseParams
from backend.gains import Gains
from backend.types import PlantState, Prediction
from sim.leg import LegParams
from sim.pilots import make_pilot
from sim.plant import SensorParams
from sim.scenarios import build_engine, metrics, run_trial


# -- eq. 6, term by term ------------------------------------------------------------------
def _tau_hat(gains: Gains, *, th=0.1, dth=0.2, th_hat=0.13, dth_hat=0.25, a=0.8) -> float:
    ctrl = MipController(LegModel(), mode="mip")
    state = PlantState(t=0.0, theta=th, dtheta=dth, tau_h=0.0)
    return ctrl.step(state, Prediction(phi=0.0, omega=1.0, theta_hat=th_hat, dtheta_hat=dth_hat, authority=a), gains).tau_hat_h


def test_eq6_term_by_term():
    g = Gains(k_s=70.0, k_d=3.0)
    base = _tau_hat(g)
    assert base == pytest.approx(0.8 * (70.0 * 0.03 + 3.0 * 0.05), rel=1e-12)
    # each term alone: d tau_hat / d theta_hat = a k_s, / d dtheta_hat = a k_d, / d theta = -a k_s, / d dtheta = -a k_d
    h = 1e-3
    assert (_tau_hat(g, th_hat=0.13 + h) - base) / h == pytest.approx(0.8 * 70.0, rel=1e-9)
    assert (_tau_hat(g, dth_hat=0.25 + h) - base) / h == pytest.approx(0.8 * 3.0, rel=1e-9)
    assert (_tau_hat(g, th=0.1 + h) - base) / h == pytest.approx(-0.8 * 70.0, rel=1e-9)
    assert (_tau_hat(g, dth=0.2 + h) - base) / h == pytest.approx(-0.8 * 3.0, rel=1e-9)
    assert _tau_hat(Gains(k_s=70.0, k_d=0.0)) == pytest.approx(0.8 * 70.0 * 0.03, rel=1e-12)
    assert _tau_hat(Gains(k_s=0.0, k_d=3.0)) == pytest.approx(0.8 * 3.0 * 0.05, rel=1e-12)
    assert _tau_hat(g, a=0.0) == 0.0


# -- the measured-acceleration SAC loop against its sampled closed form ----------------------
def test_sac_with_measured_acceleration_matches_its_sampled_closed_form():
    """No gravity, no pilot coupling: J v' + B v = tau held over each tick (exact ZOH), with eq. 7
    tau_k = c (J_hat (v_k - v_{k-1}) / dt + B_hat v_k):  v_{k+1} = p v_k + q tau_k, a 2nd-order recursion
    whose solution is A r1^k + B r2^k (r1, r2 the roots of z^2 - (p + q c (J/dt + B)) z + q c J / dt)."""
    J, B, dt, alpha = 0.03, 0.4, 1e-3, 5.0
    leg = LegParams(J=J, B=B, m=0.0, k_c=0.0, k_b=0.0)
    eng = build_engine(controller="sac", leg=leg, gains=Gains(alpha=alpha), pilot=make_pilot("sine", amplitude=0.5), substeps=20)
    v = run_trial(eng, 0.4).column("dtheta")
    c = 1.0 - 1.0 / alpha
    p = math.exp(-B * dt / J)
    q = (1.0 - p) / B
    v0 = 0.5 * 2 * math.pi
    v1 = p * v0 + q * c * B * v0  # the first tick has no previous velocity: acceleration 0
    r1, r2 = np.roots([1.0, -(p + q * c * (J / dt + B)), q * c * J / dt])
    A = np.linalg.solve([[1.0, 1.0], [r1, r2]], [v0, v1])
    k = np.arange(v.size)
    closed = (A[0] * r1**k + A[1] * r2**k).real
    assert np.max(np.abs(v - closed)) < 1e-8 * v0
    assert abs(v[-1]) > 1e-3 * v0  # not a trivial decay to zero: the loop really amplifies (J_e = J / alpha)


# -- more than the 2x of a replaying predictor ------------------------------------------------
class _Replay:
    """Predicts the pilot exactly as it is now (its true angle and velocity): delta = 0 in NOTES.md."""

    def reset(self) -> None: ...

    def step(self, state, dt, gains):
        return Prediction(phi=0.0, omega=0.0, theta_hat=state.theta_h, dtheta_hat=state.dtheta_h, authority=1.0)


def _ratio(predictor, *, sensors=None, pilot=None, T=12.0, model_error=0.0):
    pil = pilot or (lambda: make_pilot("sine", period=1.0005, amplitude=0.45))
    sac = metrics(run_trial(build_engine(controller="sac", pilot=pil(), sensors=sensors, model_error=model_error), T))
    eng = build_engine(controller="mip", pilot=pil(), sensors=sensors, model_error=model_error, predictor=predictor if isinstance(predictor, (str, PredictorParams)) else "robust")
    if not isinstance(predictor, (str, PredictorParams)):
        eng.predictor = predictor
    mip = metrics(run_trial(eng, T))
    peaks = [b["tau_h_peak"] / a["tau_h_peak"] for a, b in zip(sac["cycles"], mip["cycles"])]
    return sac["rmse_steady"] / mip["rmse_steady"], sac["rmse"] / mip["rmse"], max(peaks)


def test_a_replaying_predictor_gives_2x_and_the_robust_one_far_more():
    replay_steady, _, _ = _ratio(_Replay())
    assert 1.8 < replay_steady < 2.2  # the physics of NOTES.md: e_MIP = Z theta_h / (Z + 2K)
    steady, whole, peak = _ratio("robust", model_error=0.1)
    assert steady > 5 * replay_steady  # it anticipates: learns the lead the exoskeleton needs
    assert whole > 1.5 * replay_steady
    assert peak <= 1.0


def test_a_predictor_that_does_not_learn_is_only_a_replay():
    steady, _, _ = _ratio(PredictorParams(mode="robust", learn_scale=0.0))
    assert 1.8 < steady < 2.2


# -- jittered heel strikes ---------------------------------------------------------------------
JITTER = SensorParams(event_jitter=0.005, event_delay=0.002, seed=3)


def test_jittered_heel_strikes_on_an_unseen_period_still_beat_sac_by_far():
    steady, whole, peak = _ratio("robust", sensors=JITTER)
    assert steady > 10 and whole > 3
    assert peak <= 1.5


def test_the_time_fraction_phase_of_the_old_predictor_fails_the_jitter_bar():
    steady, _, peak = _ratio("ilc", sensors=JITTER)
    assert steady < 1.0 and peak > 1.5  # the bar above is one a non-robust predictor does not pass


def test_missed_and_false_heel_strikes_do_not_move_the_phase():
    est = PhaseEstimator(PhaseParams())
    T, dt = 1.0007, 1e-3
    rng = np.random.default_rng(2)
    strikes = [k * T for k in range(30)]
    reports = {round(s / dt) for i, s in enumerate(strikes) if i not in (7, 15, 16)}  # three missed
    reports |= {round((s + 0.43 * T) / dt) for i, s in enumerate(strikes) if i in (5, 11, 20)}  # three false
    worst = 0.0
    for k in range(int(29.5 * T / dt)):
        t = k * dt
        est.step(t, dt, k in reports)
        if t > 3 * T:
            true = 2 * math.pi * t / T
            worst = max(worst, abs((est.phi - true + math.pi) % (2 * math.pi) - math.pi))
    assert worst < 0.02  # rad: under 3.2 ms of a 1 s cycle, through every miss and false trigger
    assert est.omega == pytest.approx(2 * math.pi / T, rel=1e-3)
    assert est.rejected >= 3
    _ = rng


def test_the_phase_relocks_on_a_frequency_step():
    est = PhaseEstimator(PhaseParams())
    dt = 1e-3
    times = [k * 1.0 for k in range(5)] + [4.0 + k * 0.6 for k in range(1, 12)]
    reports = {round(s / dt) for s in times}
    for k in range(int(10.5 / dt)):
        est.step(k * dt, dt, k in reports)
    assert est.omega == pytest.approx(2 * math.pi / 0.6, rel=1e-3)
    assert est.relocks >= 1 and est.confident


# -- warm start -------------------------------------------------------------------------------------
def test_warm_start_round_trips_through_a_file_and_a_mismatch_is_refused(tmp_path, capsys):
    from console.cli import main

    ws = tmp_path / "ws.json"
    args = ["simulate", "--duration", "6", "--set", "pilot.period=1.0005"]
    assert main([*args, "--csv", str(tmp_path / "a.csv"), "--warm-start-out", str(ws)]) == 0
    state = json.loads(ws.read_text())
    assert state["format"] == "mipexo-predictor-state" and state["version"] == 1
    assert state["meta"]["pilot"]["kind"] == "sine" and state["meta"]["preset"] == "paper"
    assert main([*args, "--csv", str(tmp_path / "b.csv"), "--warm-start", str(ws)]) == 0
    cold = json.loads((tmp_path / "a.csv.json").read_text())["cycles"]
    warm = json.loads((tmp_path / "b.csv.json").read_text())["cycles"]
    assert warm[0]["rmse"] < 0.2 * cold[0]["rmse"]  # the first cycle already has the lead
    capsys.readouterr()
    assert main(["simulate", "--duration", "2", "--set", "pilot.period=1.2", "--csv", str(tmp_path / "c.csv"), "--warm-start", str(ws)]) == 2
    assert "warm-start.meta.pilot" in capsys.readouterr().err
    assert main(["simulate", "--duration", "2", "--set", "pilot.period=1.0005", "--preset", "rig_like", "--csv", str(tmp_path / "c.csv"), "--warm-start", str(ws)]) == 2
    assert "warm-start.meta.leg" in capsys.readouterr().err
    state["version"] = 99
    ws.write_text(json.dumps(state))
    assert main([*args, "--csv", str(tmp_path / "c.csv"), "--warm-start", str(ws)]) == 2
    assert "warm-start.version" in capsys.readouterr().err

"""Physics and maths of the core: energy, oscillator, DMP, LWR, SAC's closed-form error."""

import math

import numpy as np
import pytest

from backend.control import DmpParams, DmpPredictor, Oscillator, PredictorParams, RhythmicDmp
from backend.types import PlantState
from sim.leg import LegParams, energy, rk4_step
from sim.pilots import MultiPilot, SinePilot
from sim.scenarios import build_engine, run_trial


@pytest.mark.parametrize("theta0", [0.3, 1.0, 2.5])
def test_passive_frictionless_leg_conserves_energy(theta0):
    leg = LegParams.aluminium_bar(B=0.0)
    x, v, dt = theta0, 0.0, 1e-3
    E0 = energy(leg, x, v)
    drift = 0.0
    for i in range(10_000):  # 10 s at the 1 kHz control rate
        x, v = rk4_step(leg, i * dt, x, v, 0.0, dt, None)
        drift = max(drift, abs(energy(leg, x, v) - E0) / E0)
    assert drift < 1e-6


def test_aluminium_bar_matches_notes():
    leg = LegParams.aluminium_bar()
    assert leg.m == pytest.approx(0.729)
    assert leg.J == pytest.approx(0.0219, abs=1e-4)
    assert leg.l == pytest.approx(0.15)
    assert LegParams().J == pytest.approx(leg.J)


@pytest.mark.parametrize("E_start", [0.02, 0.2, 1.5, 5.0])
def test_corrected_oscillator_reaches_E0_from_above_and_below(E_start):
    p = DmpParams(E0=0.5, mu=1.0)
    osc = Oscillator(p, period=1.0)
    osc.z, osc.ku = 0.0, math.sqrt(2 * E_start)
    energies = []
    for _ in range(20_000):
        osc.step(1e-3)
        energies.append(osc.energy)
    assert abs(energies[-1] - 0.5) < 1e-6
    # monotone approach: never crosses to the other side of E0 by more than rounding
    side = np.sign(E_start - 0.5)
    assert np.all(side * (np.array(energies) - 0.5) > -1e-9)


def test_oscillator_phase_grows_at_the_gait_frequency():
    osc = Oscillator(DmpParams(), period=0.5)
    osc.reset_phase(0.0)
    unwrapped, prev = 0.0, 0.0
    for _ in range(1000):  # 1 s = two periods
        phi = osc.step(1e-3)
        unwrapped += (phi - prev) % (2 * math.pi)
        prev = phi
    assert unwrapped == pytest.approx(4 * math.pi, rel=1e-9)


def _run_dmp(dmp: RhythmicDmp, osc: Oscillator, seconds: float, dt: float = 1e-3):
    osc.reset_phase(0.0)
    out = []
    for i in range(int(round(seconds / dt))):
        phi = osc.step(dt)
        th, _ = dmp.step(phi, osc.z, osc.ku, dt, osc.tau)
        out.append(((i + 1) * dt, th))
    return np.array(out)


def test_default_dmp_reproduces_a_pretrained_sine():
    p = DmpParams()  # features [z, k u]
    dmp = RhythmicDmp(p)
    grid = np.arange(256) * 2 * math.pi / 256
    dmp.fit_cycle(math.pi / 6 * np.sin(grid), period=1.0, passes=2)
    dmp.reset(0.0)
    run = _run_dmp(dmp, Oscillator(p, 1.0), 3.0)
    t, th = run[:, 0], run[:, 1]
    err = th - math.pi / 6 * np.sin(2 * math.pi * t)
    assert np.sqrt(np.mean(err[t > 1.0] ** 2)) < 1e-4


def test_paper_features_cannot_represent_a_sine_exactly():
    """docs/PAPER.md: [z, sqrt(E0)] reproduce a sine only to ~1e-3 rad."""
    p = DmpParams(features="paper")
    dmp = RhythmicDmp(p)
    grid = np.arange(256) * 2 * math.pi / 256
    dmp.fit_cycle(math.pi / 6 * np.sin(grid), period=1.0, passes=2)
    dmp.reset(0.0)
    run = _run_dmp(dmp, Oscillator(p, 1.0), 3.0)
    err = run[:, 1] - math.pi / 6 * np.sin(2 * math.pi * run[:, 0])
    rmse = np.sqrt(np.mean(err[run[:, 0] > 1.0] ** 2))
    assert 1e-4 < rmse < 1e-2


def test_forcing_table_matches_eq3_evaluated_directly():
    dmp = RhythmicDmp(DmpParams())
    dmp.w = np.random.default_rng(1).normal(size=dmp.w.shape)
    dmp._retabulate()
    phi = np.linspace(0, 2 * math.pi, 997, endpoint=False)
    z, ku = -np.sin(phi), np.cos(phi)
    exact = dmp.forcing_exact(phi, z, ku)
    table = np.array([dmp.forcing(a, b, c) for a, b, c in zip(phi, z, ku)])
    assert np.max(np.abs(table - exact)) < 1e-4 * np.max(np.abs(exact))


def test_incremental_lwr_locks_onto_a_new_amplitude_and_frequency_within_3_cycles():
    """Learning the recorded angle once per gait cycle (eq. 5, Alg. 1), tau from the last period."""
    pred = DmpPredictor(PredictorParams(mode="paper"), DmpParams(features="zu"))
    new_A, new_T, dt = math.pi / 4, 0.5, 1e-3
    gains = build_engine().store.current
    t, errs = 0.0, []
    schedule = [(math.pi / 6, 1.0)] * 2 + [(new_A, new_T)] * 4
    for cycle, (A, T) in enumerate(schedule):
        n = int(round(T / dt))
        cyc = []
        for k in range(n):
            ph = 2 * math.pi * k / n
            th, dth = A * math.sin(ph), A * (2 * math.pi / T) * math.cos(ph)
            s = PlantState(t=t, theta=th, dtheta=dth, theta_h=th, dtheta_h=dth, tau_h=0.0, gait_event=1 if k == 0 else 0)
            cyc.append(pred.step(s, dt, gains).theta_hat - th)
            t += dt
        errs.append(float(np.sqrt(np.mean(np.square(cyc)))))
    # cycles after the switch: index 2 is the switch itself (old pattern), then it must lock on
    assert errs[2] > 1e-2
    assert errs[2 + 3] < 1e-3, errs
    assert abs(pred.osc.period - new_T) < 1e-9


@pytest.mark.parametrize("alpha,model_error", [(5.0, 0.0), (10.0, 0.2), (100.0, 0.2)])
def test_sac_implicit_matches_closed_form_steady_state_error(alpha, model_error):
    """Linear loop (no gravity): e = Z th_h / (Z + K), Z = J_e s^2 + B_e s, K = k_b s + k_c (docs/PAPER.md)."""
    from backend.gains import Gains

    leg = LegParams(g=0.0)
    pilot = SinePilot(amplitude=0.1, omega=2 * math.pi)
    eng = build_engine(controller="sac", accel="implicit", pilot=pilot, leg=leg, model_error=model_error, gains=Gains(alpha=alpha), substeps=4)
    log = run_trial(eng, 6.0)
    t = log.column("t")
    e = (log.column("theta_h") - log.column("theta"))[t >= 3.0]
    ts = t[t >= 3.0]
    w = pilot.omega
    # complex amplitude of the simulated error by projection on exp(i w t)
    sim = 2 * np.mean(e * np.exp(-1j * w * ts))
    c = 1 - 1 / alpha
    Je = leg.J - c * (1 - model_error) * leg.J
    Be = leg.B - c * (1 - model_error) * leg.B
    s = 1j * w
    Z = Je * s**2 + Be * s
    K = leg.k_b * s + leg.k_c
    theory = Z / (Z + K) * (pilot.amplitude / 1j)  # th_h = A sin(w t) = Im(A e^{iwt}) -> complex amplitude A / i
    assert abs(sim - theory) < 0.05 * abs(theory)


def test_multi_pilot_is_C2_smooth_with_nine_cycles():
    p = MultiPilot()
    t = np.arange(0.0, p.duration(), 1e-4)
    th = np.array([p(x)[0] for x in t])
    dth = np.array([p(x)[1] for x in t])
    assert p.phase(p.duration()) == pytest.approx(9 * 2 * math.pi, abs=1e-6)
    assert np.max(np.abs(np.gradient(th, t) - dth)[2:-2]) < 1e-3  # analytic velocity is the derivative
    acc = np.gradient(dth, t)
    jerk_step = np.max(np.abs(np.diff(acc)))  # no jumps in acceleration anywhere (C2)
    assert jerk_step < 0.5


@pytest.mark.parametrize("lam", [1.0, 0.995, 0.9])
def test_closed_form_lwr_equals_the_incremental_recursion(lam):
    rng = np.random.default_rng(3)
    a, b = RhythmicDmp(DmpParams()), RhythmicDmp(DmpParams())
    a.w = rng.normal(size=a.w.shape)
    b.w = a.w.copy()
    phi = np.arange(256) * 2 * math.pi / 256
    z, ku, y = -np.sin(phi), np.cos(phi), rng.normal(size=256)
    a.learn(phi, z, ku, y, lam=lam, incremental=True)
    b.learn(phi, z, ku, y, lam=lam)
    assert np.max(np.abs(a.w - b.w)) < 1e-9 * np.max(np.abs(a.w))


@pytest.mark.parametrize("substeps", [1, 3])
@pytest.mark.parametrize("pilot", [SinePilot(), MultiPilot()], ids=["sine", "multi"])
def test_sim_plant_steps_exactly_as_the_one_dof_dynamics_interface(pilot, substeps):
    """SimPlant's 1-DOF read (RK4 called directly, the pilot's start sample reused from the
    last step's end) gives bit for bit the state of stepping ``dynamics.ONE_DOF`` by hand."""
    from backend.types import Command
    from sim.dynamics import ONE_DOF
    from sim.plant import SimPlant

    dt = 1e-3
    plant = SimPlant(pilot, dt=dt, substeps=substeps)
    leg = plant.leg
    q, dq = ONE_DOF.initial(pilot)
    tau, end, t0 = 0.0, [0.0, 0.0], 0.0
    worst = 0.0
    for k in range(3000):
        t = k * dt
        st = plant.read(t, dt)
        e = None
        if t > t0:
            n = max(1, round((t - t0) / dt)) * substeps
            h = (t - t0) / n
            for i in range(n):
                q, dq = ONE_DOF.step(leg, t0 + i * h, q, dq, tau, h, pilot, end)
            e, t0 = end, t
        xh, vh = ONE_DOF.pilot_at(pilot, t, e)
        assert (st.theta, st.dtheta, st.theta_h, st.dtheta_h) == (q, dq, xh, vh), f"tick {k}"
        assert st.tau_h == leg.k_c * (xh - q) + leg.k_b * (vh - dq)
        worst = max(worst, abs(xh - q))
        tau = 2.0 * math.sin(7.0 * t)  # a torque that changes every tick, held over the next
        plant.write(Command(tau=tau))
    assert worst > 1e-3  # the leg really moved against its pilot

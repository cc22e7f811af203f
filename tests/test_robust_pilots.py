"""Pilots as data (registry, CSV file, waveforms), gait-event sensing, simulate presets."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from backend.params import ParameterError
from sim.pilots import PILOT_PARAMS, make_pilot, pilot_from_settings
from sim.plant import SensorParams
from sim.scenarios import build_engine, run_trial
from sim.sensing import GaitEventSensor


def _write_csv(path, t, y, hs=None):
    cols = [t, y] + ([hs] if hs is not None else [])
    head = "t,theta_h" + (",heel_strike" if hs is not None else "")
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=head, comments="", fmt="%.12g")


def test_pilot_file_spline_reproduces_a_sampled_sine_and_its_velocity(tmp_path):
    rng = np.random.default_rng(3)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.004, 0.009, 1200))])  # irregular sampling, ~7.8 s
    A, w = 0.5, 2 * math.pi / 1.3
    _write_csv(tmp_path / "p.csv", t, A * np.sin(w * t))
    pilot = make_pilot("file", path=str(tmp_path / "p.csv"))
    tt = np.linspace(0.2, t[-1] - 0.2, 777)
    got = np.array([pilot(x) for x in tt])
    assert np.max(np.abs(got[:, 0] - A * np.sin(w * tt))) < 2e-7
    assert np.max(np.abs(got[:, 1] - A * w * np.cos(w * tt))) < 2e-4
    # C2: velocity continuous across a knot (one-sided difference quotients agree)
    k = t[500]
    v_left, v_right = pilot(k - 1e-7)[1], pilot(k + 1e-7)[1]
    assert abs(v_left - v_right) < 1e-5
    # mid-range detector: upward zero crossings of the sine, every 1.3 s
    assert pilot.detector == "mid-range upward crossing"
    assert np.allclose(np.diff(pilot.starts), 1.3, atol=2e-4)
    assert abs(pilot.starts[0] - 1.3) < 2e-4  # t = 0 is on the crossing but not armed from below yet


def test_pilot_file_heel_strike_column_and_refusals(tmp_path):
    t = np.arange(0.0, 5.0005, 0.01)
    hs = np.zeros_like(t)
    hs[[0, 110, 230, 350]] = 1
    _write_csv(tmp_path / "h.csv", t, 0.3 * np.sin(t), hs)
    pilot = make_pilot("file", path=str(tmp_path / "h.csv"))
    assert pilot.starts == pytest.approx([0.0, 1.1, 2.3, 3.5])
    assert pilot.phase(2.3 + 0.6) == pytest.approx(2 * math.pi * (2 + 0.5))
    with pytest.raises(ParameterError, match="pilot.t"):
        pilot(5.1)
    from console.cli import main

    rc = main(["simulate", "--pilot-file", str(tmp_path / "h.csv"), "--duration", "6", "--csv", str(tmp_path / "o.csv")])
    assert rc == 2 and not (tmp_path / "o.csv").exists()
    (tmp_path / "bad.csv").write_text("time,angle\n0,1\n")
    with pytest.raises(ParameterError, match="header"):
        make_pilot("file", path=str(tmp_path / "bad.csv"))


@pytest.mark.parametrize("kind", sorted(PILOT_PARAMS))
def test_every_registered_pilot_has_a_velocity_that_is_its_angles_derivative(kind):
    pilot = make_pilot(kind)
    h = 1e-6
    for t in (0.137, 1.91, 3.3):
        num = (pilot(t + h)[0] - pilot(t - h)[0]) / (2 * h)
        assert pilot(t)[1] == pytest.approx(num, rel=1e-5, abs=1e-6)
    assert pilot.phase(0.0) == pytest.approx(0.0, abs=1e-12)


def test_pilot_settings_by_name_with_range_errors():
    p = pilot_from_settings("sine", {"amplitude": "0.4", "period": "1.0005"})
    assert p.amplitude == 0.4 and p.omega == pytest.approx(2 * math.pi / 1.0005)
    assert pilot_from_settings("sine", {"omega": str(3 * math.pi)}).omega == pytest.approx(3 * math.pi)
    with pytest.raises(ParameterError, match="SineParams.amplitude"):
        pilot_from_settings("sine", {"amplitude": "2"})
    with pytest.raises(ParameterError, match="pilot.wobble"):
        pilot_from_settings("sine", {"wobble": "1"})
    knee = make_pilot("knee")
    y = np.array([knee(t)[0] for t in np.linspace(0, knee.period(), 400, endpoint=False)])
    assert abs(y.mean()) < 1e-3 and 0.9 < y.max() - y.min() < 1.2  # ~60 deg of knee flexion, centred


def test_event_sensor_jitter_is_late_only_and_bounded():
    s = GaitEventSensor(event_delay=0.003, event_jitter=0.005, seed=7)
    w = 2 * math.pi / 1.0007
    dt = 1e-3
    s.reset(0.0, 0.0)
    for k in range(1, 40000):
        s.update(k * dt, w * k * dt)
    true, rep = np.array(s.true_events), np.array(s.reported)
    assert len(true) == len(rep) == 40
    lag = rep - true
    assert lag.min() >= 0.003 - 1e-12 and lag.max() <= 0.003 + 0.005 + dt + 1e-12
    assert np.std(lag) > 0.001  # really jittered
    assert np.allclose(np.diff(true), 1.0007, atol=1e-9)  # true heel strikes located between ticks


def test_missed_and_spurious_events_at_their_rates():
    s = GaitEventSensor(event_miss=0.2, event_spurious=0.1, seed=11)
    s.reset(0.0, 0.0)
    w = 2 * math.pi
    for k in range(1, 2_000_001):
        s.update(k * 1e-3, w * k * 1e-3)
    n = len(s.true_events)
    assert n == 2001
    assert len(s.reported) == pytest.approx(n * (0.8 + 0.1), rel=0.05)


def test_both_controllers_of_a_comparison_see_the_same_events():
    sensors = SensorParams(event_jitter=0.005, event_miss=0.1, event_spurious=0.1, velocity_noise=0.01, seed=5)
    ev = {}
    for ctrl in ("sac", "mip"):
        log = run_trial(build_engine(controller=ctrl, sensors=sensors, pilot=make_pilot("sine", period=1.0005)), 12.0)
        ev[ctrl] = log.column("gait_event")
    assert np.array_equal(ev["sac"], ev["mip"])
    ideal = run_trial(build_engine(controller="sac", pilot=make_pilot("sine", period=1.0005)), 12.0).column("gait_event")
    assert not np.array_equal(ev["sac"], ideal)
    assert np.flatnonzero(ideal).tolist()[:3] == [0, 1001, 2001]


def test_simulate_preset_rig_like_is_named_in_the_sidecar(tmp_path):
    from console.cli import main

    out = tmp_path / "r.csv"
    rc = main(["simulate", "--preset", "rig_like", "--pilot", "harmonics", "--set", "pilot.period=1.1", "--duration", "2", "--csv", str(out), "--set", "sensors.event_jitter=0.004"])
    assert rc == 0
    side = json.loads((tmp_path / "r.csv.json").read_text())
    assert side["preset"] == "rig_like"
    assert side["plant"]["leg"]["J"] == pytest.approx(0.457)
    assert side["plant"]["sensors"]["encoder_counts"] == 16384 and side["plant"]["sensors"]["event_jitter"] == 0.004
    assert side["accel"]["cutoff_hz"] == 50.0
    assert side["plant"]["pilot"]["kind"] == "harmonics"

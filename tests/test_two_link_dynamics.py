"""The two-link swing leg (eqs. 9-10 corrected): physics invariants, plant, URDF, gait data."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from backend.control.two_link_model import joint_terms, to_joint, to_paper
from backend.params import ParameterError
from sim.gait import GaitParams, GaitPilot, cadence_for_speed, load_gait_data, stride_period
from sim.two_link import (
    URDF_DIR,
    TwoLinkParams,
    TwoLinkPlant,
    coriolis,
    coriolis_matrix,
    energy,
    forward_dynamics,
    gravity,
    leg_1dof_urdf,
    mass_matrix,
    rk4_step,
    two_link_urdf,
)

RNG = np.random.default_rng(7)
ROD = TwoLinkParams.uniform_rods(3.0, 0.4263, 2.0, 0.4280)
ODD = TwoLinkParams(m1=4.0, l1=0.45, c1=0.17, I1=0.05, m2=1.5, l2=0.42, c2=0.13, I2=0.02)  # not uniform rods
STATES = [(RNG.uniform(-3, 3, 2), RNG.uniform(-4, 4, 2)) for _ in range(6)]


def test_uniform_rods_give_eq10_corrected():
    m1, l1, m2, l2 = 3.0, 0.4263, 2.0, 0.4280
    for q, dq in STATES:
        t2 = q[1]
        M = mass_matrix(q, ROD)
        M11 = m1 * l1**2 / 3 + m2 * l1**2 + m2 * l2**2 / 3 + m2 * l1 * l2 * math.cos(t2)
        M12 = m2 * l2**2 / 3 + 0.5 * m2 * l1 * l2 * math.cos(t2)
        assert M == pytest.approx(np.array([[M11, M12], [M12, m2 * l2**2 / 3]]), rel=1e-12)  # M22 = m2 l2^2 / 3
        h = 0.5 * m2 * l1 * l2 * math.sin(t2)
        assert coriolis(q, dq, ROD) == pytest.approx(h * np.array([-(2 * dq[0] * dq[1] + dq[1] ** 2), dq[0] ** 2]), rel=1e-12, abs=1e-12)
        g = 9.81
        G1 = (0.5 * m1 + m2) * g * l1 * math.cos(q[0]) + 0.5 * m2 * g * l2 * math.cos(q[0] + q[1])
        assert gravity(q, ROD) == pytest.approx([G1, 0.5 * m2 * g * l2 * math.cos(q[0] + q[1])], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("p", [ROD, ODD], ids=["rods", "non-uniform"])
def test_mass_matrix_symmetric_positive_definite(p):
    for t2 in np.linspace(-math.pi, math.pi, 37):
        M = mass_matrix(np.array([0.3, t2]), p)
        assert M[0, 1] == M[1, 0]
        assert np.all(np.linalg.eigvalsh(M) > 0.0)


@pytest.mark.parametrize("p", [ROD, ODD], ids=["rods", "non-uniform"])
def test_mdot_minus_2c_is_skew_symmetric(p):
    eps = 1e-6
    for q, dq in STATES:
        Mdot = (mass_matrix(q + eps * dq, p) - mass_matrix(q - eps * dq, p)) / (2 * eps)
        C = coriolis_matrix(q, dq, p)
        assert C @ dq == pytest.approx(coriolis(q, dq, p), abs=1e-12)
        N = Mdot - 2.0 * C
        assert np.max(np.abs(N + N.T)) < 1e-7 * (1 + np.max(np.abs(Mdot)))


def _lagrangian(q, dq, p):
    V = energy(q, np.zeros(2), p)
    return energy(q, dq, p) - 2.0 * V  # T - V = (T + V) - 2 V


@pytest.mark.parametrize("p", [ROD, ODD], ids=["rods", "non-uniform"])
def test_equations_match_numerical_euler_lagrange(p):
    """d/dt dL/dq' - dL/dq = tau, with every derivative taken numerically from L = T - V alone."""
    h = 1e-4
    for q, dq in STATES:
        ddq = RNG.uniform(-5, 5, 2)
        E = np.eye(2)

        def dL_ddq(qq, vv):
            return np.array([(_lagrangian(qq, vv + h * e, p) - _lagrangian(qq, vv - h * e, p)) / (2 * h) for e in E])

        # total time derivative along (q, dq, ddq)
        ddt = (dL_ddq(q + h * dq, dq + h * ddq) - dL_ddq(q - h * dq, dq - h * ddq)) / (2 * h)
        dL_dq = np.array([(_lagrangian(q + h * e, dq, p) - _lagrangian(q - h * e, dq, p)) / (2 * h) for e in E])
        tau_numeric = ddt - dL_dq
        tau_model = mass_matrix(q, p) @ ddq + coriolis(q, dq, p) + gravity(q, p)
        assert tau_model == pytest.approx(tau_numeric, rel=1e-6, abs=1e-6)
        # and forward dynamics inverts it (no friction)
        pf = p.replace(B1=0.0, B2=0.0)
        assert forward_dynamics(q, dq, tau_model, pf) == pytest.approx(ddq, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("p", [ROD, ODD], ids=["rods", "non-uniform"])
def test_passive_frictionless_swing_conserves_energy(p):
    p = p.replace(B1=0.0, B2=0.0)
    q, dq = (-math.pi / 2 + 0.7, -0.9), (0.5, -1.5)
    E0 = energy(q, dq, p)
    Es = []
    for _ in range(10_000):  # 10 s at 1 kHz
        q, dq = rk4_step(p, 0.0, q, dq, (0.0, 0.0), 1e-3)
        Es.append(energy(q, dq, p))
    drift = max(abs(e - E0) for e in Es) / E0
    assert drift < 1e-6


def test_printed_m22_breaks_energy_conservation():
    """Eq. 10 as printed (M22 = 2/3 m2 l2^2) does not conserve energy; the corrected one does (docs/PAPER.md)."""
    p = ROD.replace(B1=0.0, B2=0.0)

    def f(y, printed):
        q, dq = y[:2], y[2:]
        M = mass_matrix(q, p)
        if printed:
            M[1, 1] += p.m2 * p.l2**2 / 3
        return np.concatenate([dq, np.linalg.solve(M, -coriolis(q, dq, p) - gravity(q, p))])

    drifts = {}
    for printed in (False, True):
        y = np.array([-math.pi / 2 + 0.7, -0.9, 0.0, 0.0])
        E0 = energy(y[:2], y[2:], p)
        worst, h = 0.0, 2e-3
        for _ in range(2500):  # 5 s
            k1 = f(y, printed)
            k2 = f(y + 0.5 * h * k1, printed)
            k3 = f(y + 0.5 * h * k2, printed)
            k4 = f(y + h * k3, printed)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            worst = max(worst, abs(energy(y[:2], y[2:], p) - E0) / E0)
        drifts[printed] = worst
    assert drifts[False] < 1e-6
    assert drifts[True] > 1e-2


def test_joint_coordinates_are_a_consistent_change_of_variables():
    for q, dq in STATES:
        x, dx = to_joint(q, dq)
        q2, dq2 = to_paper(x, dx)
        assert q2 == pytest.approx(q) and dq2 == pytest.approx(dq)
        Mx, Cx, Gx = joint_terms(x, dx, ODD)
        S = np.diag([1.0, -1.0])
        assert Mx == pytest.approx(S @ mass_matrix(q, ODD) @ S)
        assert Cx == pytest.approx(S @ coriolis(q, dq, ODD))
        assert Gx == pytest.approx(S @ gravity(q, ODD))


def test_params_are_validated():
    with pytest.raises(ParameterError, match="c1"):
        TwoLinkParams(c1=0.9)
    with pytest.raises(ParameterError, match="m2"):
        TwoLinkParams(m2=-1.0)


def test_plant_starts_strapped_and_hangs_still_without_pilot_motion():
    pilot = GaitPilot(GaitParams(speed=1.0))
    plant = TwoLinkPlant(pilot)
    s = plant.read(0.0, plant.dt)
    assert s.gait_event == 1 and s.stance
    assert s.theta == pytest.approx(s.theta_h) and s.tau_h == pytest.approx(np.zeros(2))
    # gait events: one per stride, at the swing -> stance transitions
    T = pilot.period()
    events = [plant.read(k * 1e-3, 1e-3).gait_event for k in range(1, int(3 * T / 1e-3))]
    assert sum(events) == 2
    assert plant.describe()["pilot"]["kind"] == "gait"


# --- gait data and cadence ------------------------------------------------------------------


def test_gait_data_loads_with_units_and_consistency():
    d = load_gait_data()
    assert d.hip.shape == (5, 51) and d.percent[0] == 0 and d.percent[-1] == 100
    assert np.degrees(d.hip).max() < 50 and np.degrees(d.knee).max() > 55  # rad, knee peak in swing
    assert d.speed_hat == pytest.approx(d.step_length_hat * d.cadence_hat, abs=5e-3)  # v = step length x cadence
    a, b = d.power_law()
    assert 0.5 < b < 0.65


def test_cadence_grows_with_speed_like_published_adult_values():
    cad = [cadence_for_speed(v) for v in (0.4, 0.8, 1.2)]
    assert cad[0] < cad[1] < cad[2]
    assert 95 <= cadence_for_speed(1.0) <= 110  # adults near 1 m/s walk at ~100 steps/min
    assert stride_period(1.2) == pytest.approx(120.0 / cad[2])
    with pytest.raises(ParameterError):
        cadence_for_speed(5.0)


def test_simulated_foot_contact_matches_published_foot_off():
    d = load_gait_data()
    for gi, v_hat in enumerate(d.speed_hat[:4]):
        v = v_hat * math.sqrt(9.81 * 0.854)
        pilot = GaitPilot(GaitParams(speed=float(v)))
        T = pilot.period()
        ts = np.arange(0.0, T, 1e-3)
        st = np.array([pilot.contact(t) for t in ts])
        off = ts[np.flatnonzero(st[:-1] & ~st[1:])[0] + 1]
        foot_off_pct = (100.0 * off / T + pilot.heel_strike_percent) % 100.0
        assert abs(foot_off_pct - d.foot_off_percent[gi]) < 4.0


def test_pilot_velocity_is_the_derivative_and_speed_changes_are_smooth():
    pilot = GaitPilot(GaitParams(speed=1.0, speed_ramp=0.5))
    pilot.set_speed(0.6, 2.0)
    h = 1e-6
    for t in (0.3, 1.0, 2.2, 2.45, 4.0):
        x1, _ = pilot(t + h)
        x0, _ = pilot(t - h)
        assert pilot(t)[1] == pytest.approx((x1 - x0) / (2 * h), rel=1e-6, abs=1e-6)
    assert pilot.period(5.0) == pytest.approx(stride_period(0.6))


# --- URDF -----------------------------------------------------------------------------------


def test_urdf_files_are_the_generated_ones():
    assert (URDF_DIR / "leg_two_link.urdf").read_text() == two_link_urdf(TwoLinkParams())
    assert (URDF_DIR / "leg_1dof.urdf").read_text() == leg_1dof_urdf()


def _check_urdf_two_link(links: dict, joints: dict):
    p = TwoLinkParams()
    assert links["thigh"]["mass"] == pytest.approx(p.m1) and links["shank"]["mass"] == pytest.approx(p.m2)
    assert links["thigh"]["com"] == pytest.approx(-p.c1) and links["shank"]["com"] == pytest.approx(-p.c2)
    assert links["thigh"]["iyy"] == pytest.approx(p.I1) and links["shank"]["iyy"] == pytest.approx(p.I2)
    assert joints["knee"] == pytest.approx(-p.l1) and joints["ankle_frame"] == pytest.approx(-p.l2)


def test_urdf_masses_and_lengths_equal_the_simulator_xml():
    root = ET.parse(URDF_DIR / "leg_two_link.urdf").getroot()
    links = {}
    for link in root.iter("link"):
        inert = link.find("inertial")
        if inert is not None:
            links[link.get("name")] = {
                "mass": float(inert.find("mass").get("value")),
                "com": float(inert.find("origin").get("xyz").split()[2]),
                "iyy": float(inert.find("inertia").get("iyy")),
            }
    joints = {j.get("name"): float(j.find("origin").get("xyz").split()[2]) for j in root.iter("joint")}
    _check_urdf_two_link(links, joints)


def test_urdf_loads_with_yourdfpy_and_its_kinematics_match():
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(URDF_DIR / "leg_two_link.urdf"), build_scene_graph=True, load_meshes=False)
    links = {
        l.name: {"mass": l.inertial.mass, "com": l.inertial.origin[2, 3], "iyy": l.inertial.inertia[1, 1]}
        for l in urdf.robot.links
        if l.inertial is not None
    }
    joints = {j.name: j.origin[2, 3] for j in urdf.robot.joints}
    _check_urdf_two_link(links, joints)
    assert urdf.actuated_joint_names == ["hip", "knee"]
    p = TwoLinkParams()
    hip, knee = 0.4, 0.9
    urdf.update_cfg([hip, knee])
    ankle = urdf.get_transform("ankle", "base")[:3, 3]
    assert ankle[0] == pytest.approx(p.l1 * math.sin(hip) + p.l2 * math.sin(hip - knee))
    assert ankle[2] == pytest.approx(-(p.l1 * math.cos(hip) + p.l2 * math.cos(hip - knee)))
    one = yourdfpy.URDF.load(str(URDF_DIR / "leg_1dof.urdf"), build_scene_graph=True, load_meshes=False)
    from sim.leg import LegParams

    leg = LegParams()
    link = [l for l in one.robot.links if l.inertial is not None][0]
    assert link.inertial.mass == pytest.approx(leg.m)
    assert link.inertial.inertia[1, 1] + leg.m * leg.l**2 == pytest.approx(leg.J)  # parallel axis: J about the joint
    assert -link.inertial.origin[2, 3] == pytest.approx(leg.l)


def test_unrolled_rk4_is_the_textbook_rk4_of_accel_to_the_last_bit():
    """sim._two_link_rk4.rk4_step unrolls _accel four times for speed: the same numbers, bit for bit."""
    from sim._two_link_rk4 import HIP_OFFSET, _accel, rk4_step

    def reference(p, t, q, dq, tau, h, pilot):
        (t1, t2), (d1, d2), h2 = q, dq, 0.5 * h
        if pilot is None:
            kc = kb = 0.0
            u = ((tau[0], tau[1]),) * 3
        else:
            kc, kb = p.k_c, p.k_b
            u = []
            for ts in (t, t + h2, t + h):
                hh, kk, dh, dk = pilot.sample(ts)
                u.append((tau[0] + kc * (hh - HIP_OFFSET) + kb * dh, tau[1] - kc * kk - kb * dk))
        a1, b1 = _accel(p, t1, t2, d1, d2, *u[0], kc, kb)
        x1, x2, v1, v2 = t1 + h2 * d1, t2 + h2 * d2, d1 + h2 * a1, d2 + h2 * b1
        a2, b2 = _accel(p, x1, x2, v1, v2, *u[1], kc, kb)
        y1, y2, w1, w2 = t1 + h2 * v1, t2 + h2 * v2, d1 + h2 * a2, d2 + h2 * b2
        a3, b3 = _accel(p, y1, y2, w1, w2, *u[1], kc, kb)
        z1, z2, s1, s2 = t1 + h * w1, t2 + h * w2, d1 + h * a3, d2 + h * b3
        a4, b4 = _accel(p, z1, z2, s1, s2, *u[2], kc, kb)
        h6 = h / 6.0
        return (
            (t1 + h6 * (d1 + 2.0 * v1 + 2.0 * w1 + s1), t2 + h6 * (d2 + 2.0 * v2 + 2.0 * w2 + s2)),
            (d1 + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4), d2 + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)),
        )

    rng = np.random.default_rng(11)
    p = TwoLinkParams()
    for pilot in (None, GaitPilot(GaitParams())):
        for _ in range(200):
            t = float(rng.uniform(0.0, 5.0))
            q = tuple(float(v) for v in rng.uniform(-1.5, 1.5, 2))
            dq = tuple(float(v) for v in rng.uniform(-6.0, 6.0, 2))
            tau = tuple(float(v) for v in rng.uniform(-30.0, 30.0, 2))
            assert rk4_step(p, t, q, dq, tau, 1e-3, pilot) == reference(p, t, q, dq, tau, 1e-3, pilot)

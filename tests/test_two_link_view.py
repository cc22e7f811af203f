"""The two-link leg drawn from its URDF: geometry equals the simulator's, poses match its kinematics."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest

from console.web.legs_view import URDF_PATH, link_poses, read_leg_geometry
from sim.two_link import TwoLinkParams


def test_geometry_read_from_the_urdf_equals_the_simulator():
    g = read_leg_geometry(URDF_PATH)
    p = TwoLinkParams()
    assert g.thigh_length == pytest.approx(p.l1) and g.shank_length == pytest.approx(p.l2)
    assert g.masses == {"thigh": pytest.approx(p.m1), "shank": pytest.approx(p.m2)}
    assert g.knee_offset == pytest.approx((0.0, 0.0, -p.l1))


@pytest.mark.parametrize("hip,knee", [(0.0, 0.0), (0.5, 0.2), (-0.3, 1.1)])
def test_drawn_ankle_is_the_kinematic_ankle(hip, knee):
    g = read_leg_geometry()
    p = TwoLinkParams()
    ankle = link_poses(g, hip, knee)["ankle"]
    assert ankle[0] == pytest.approx(p.l1 * math.sin(hip) + p.l2 * math.sin(hip - knee))
    assert ankle[2] == pytest.approx(-(p.l1 * math.cos(hip) + p.l2 * math.cos(hip - knee)))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_legs_and_gui_build_on_a_viser_server():
    viser = pytest.importorskip("viser")
    from console.web.legs_view import add_joint_gui, add_legs

    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        legs = add_legs(server)
        legs.update(np.array([0.3, 0.6]), np.array([0.29, 0.61]), np.array([0.31, 0.58]))
        speeds = []
        gui = add_joint_gui(server, on_speed=speeds.append)
        t = np.linspace(0, 1, 50)
        cols = {"t": t, **{f"{f}_{j}": np.sin(t) for f in ("theta_h", "theta", "theta_hat", "tau_h") for j in ("hip", "knee")}}
        gui.update(cols, phi=1.0, stance=False)
        assert "swing" in gui.readout.content
        assert legs._hips["exo"].wxyz[0] == pytest.approx(math.cos(0.145))
    finally:
        server.stop()

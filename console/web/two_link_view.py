"""Drawing the two-link HUALEX leg in the viser view, from its URDF.

What the console's :class:`~console.web.view.ConsoleView` calls for a two-link trial:

- :func:`add_two_link_legs` adds three legs (pilot ghost, exoskeleton,
  predicted) to a viser scene; their links are boxes sized from
  ``assets/urdf/leg_two_link.urdf`` (lengths, widths, joint origins and axes),
  in nested frames ``<prefix>/<leg>/thigh`` and ``.../knee/shank`` so one
  rotation per joint moves a leg.  ``handle.update(theta_h, theta, theta_hat)``
  poses all three from joint angles (hip, knee flexion; rad) inside one
  ``server.atomic()``.
- :func:`add_two_link_gui` adds the walking-speed slider (simulation), a gait
  phase / stance readout and per-joint uPlot plots; ``handle.update(history)``
  refreshes them from columns named like the CSV (``theta_h_hip`` ...).
- :func:`read_leg_geometry` and :func:`link_poses` are the pure parts (no
  viser), used by both and by the tests.

Threading: as in ConsoleView, call ``update`` from the view thread only.
The URDF is read with the standard library's XML parser; a yourdfpy-based
:class:`viser.extras.ViserUrdf` needs meshes and a yourdfpy install, and boxes
are what the URDF's visuals are anyway.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = [
    "URDF_PATH",
    "LegGeometry",
    "read_leg_geometry",
    "link_poses",
    "TwoLinkLegsHandle",
    "add_two_link_legs",
    "TwoLinkGuiHandle",
    "add_two_link_gui",
    "LEG_STYLES",
]

URDF_PATH = Path(__file__).resolve().parents[2] / "assets" / "urdf" / "leg_two_link.urdf"

LEG_STYLES = {
    # name: (rgb, opacity, width scale, y offset)
    "pilot": ((150, 150, 150), 0.35, 1.25, 0.06),
    "exo": ((31, 119, 180), None, 1.0, 0.0),
    "pred": ((255, 127, 14), 0.45, 0.75, -0.06),
}


@dataclass(frozen=True)
class LegGeometry:
    """What drawing needs from the URDF (m, unit axes in the URDF frame: x forward, z up)."""

    thigh_length: float
    shank_length: float
    width: float
    hip_axis: tuple[float, float, float]
    knee_axis: tuple[float, float, float]
    knee_offset: tuple[float, float, float]
    masses: dict


def _floats(text: str | None) -> tuple[float, ...]:
    return tuple(float(v) for v in (text or "").split())


def read_leg_geometry(path: str | Path = URDF_PATH) -> LegGeometry:
    """Read link lengths, widths, joint axes and masses from the two-link URDF."""
    root = ET.parse(path).getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    links = {l.get("name"): l for l in root.iter("link")}

    def box(link: str) -> tuple[float, float, float]:
        return _floats(links[link].find("visual/geometry/box").get("size"))

    def axis(j: str) -> tuple[float, float, float]:
        return _floats(joints[j].find("axis").get("xyz"))

    thigh, shank = box("thigh"), box("shank")
    masses = {n: float(l.find("inertial/mass").get("value")) for n, l in links.items() if l.find("inertial") is not None}
    return LegGeometry(
        thigh_length=thigh[2],
        shank_length=shank[2],
        width=thigh[0],
        hip_axis=axis("hip"),
        knee_axis=axis("knee"),
        knee_offset=_floats(joints["knee"].find("origin").get("xyz")),
        masses=masses,
    )


def _quat(axis: tuple[float, float, float], angle: float) -> tuple[float, float, float, float]:
    """wxyz of a rotation by ``angle`` about the unit ``axis`` (NaN -> identity)."""
    h = 0.5 * (angle if math.isfinite(angle) else 0.0)
    s = math.sin(h)
    return (math.cos(h), axis[0] * s, axis[1] * s, axis[2] * s)


def link_poses(geom: LegGeometry, hip: float, knee: float) -> dict[str, np.ndarray]:
    """World positions (URDF frame, hip at the origin) of the knee and the ankle for joint angles (rad)."""
    ay = -geom.hip_axis[1]  # hip axis -y: positive = thigh forward
    by = geom.knee_axis[1]  # knee axis +y: positive = shank back
    a = ay * hip
    knee_p = np.array([geom.thigh_length * math.sin(a), 0.0, -geom.thigh_length * math.cos(a)])
    b = a - by * knee
    ankle = knee_p + np.array([geom.shank_length * math.sin(b), 0.0, -geom.shank_length * math.cos(b)])
    return {"hip": np.zeros(3), "knee": knee_p, "ankle": ankle}


class TwoLinkLegsHandle:
    """The three drawn legs; :meth:`update` poses them."""

    def __init__(self, server, geom: LegGeometry, hips: dict, knees: dict) -> None:
        self.server = server
        self.geom = geom
        self._hips = hips
        self._knees = knees

    def update(self, theta_h, theta, theta_hat) -> None:
        """Pose pilot, exoskeleton and prediction from (hip, knee) angle pairs (rad; NaN hides nothing)."""
        g = self.geom
        with self.server.atomic():
            for name, x in (("pilot", theta_h), ("exo", theta), ("pred", theta_hat)):
                if name not in self._hips:
                    continue
                x = np.asarray(x, dtype=float).reshape(2)
                self._hips[name].wxyz = _quat(g.hip_axis, float(x[0]))
                self._knees[name].wxyz = _quat(g.knee_axis, float(x[1]))

    def set_visible(self, visible: bool) -> None:
        """Show or hide all three legs (a frame's visibility hides its children)."""
        for h in self._hips.values():
            h.visible = bool(visible)

    def remove(self) -> None:
        for h in (*self._knees.values(), *self._hips.values()):
            h.remove()


def add_two_link_legs(server, urdf: str | Path = URDF_PATH, *, prefix: str = "/two_link", legs=("pilot", "exo", "pred")) -> TwoLinkLegsHandle:
    """Add pilot / exoskeleton / predicted two-link legs to ``server.scene`` (boxes from the URDF)."""
    geom = read_leg_geometry(urdf)
    s = server.scene
    hips, knees = {}, {}
    for name in legs:
        color, opacity, wscale, dy = LEG_STYLES[name]
        w = geom.width * wscale
        hip = s.add_frame(f"{prefix}/{name}", show_axes=False, position=(0.0, dy, 0.0))
        s.add_box(f"{prefix}/{name}/thigh", color=color, dimensions=(w, w, geom.thigh_length), position=(0.0, 0.0, -0.5 * geom.thigh_length), opacity=opacity)
        knee = s.add_frame(f"{prefix}/{name}/knee", show_axes=False, position=geom.knee_offset)
        s.add_box(f"{prefix}/{name}/knee/shank", color=color, dimensions=(w, w, geom.shank_length), position=(0.0, 0.0, -0.5 * geom.shank_length), opacity=opacity)
        hips[name], knees[name] = hip, knee
    return TwoLinkLegsHandle(server, geom, hips, knees)


class TwoLinkGuiHandle:
    """Walking-speed slider, gait readout and per-joint plots."""

    def __init__(self, speed, readout, plots: dict, torque_plot, folder=None) -> None:
        self.speed = speed
        self.readout = readout
        self.plots = plots
        self.torque_plot = torque_plot
        self.folder = folder

    def set_visible(self, visible: bool) -> None:
        """Show or hide the walking folder and the per-joint plots."""
        for h in (self.folder, *self.plots.values(), self.torque_plot):
            if h is not None:
                h.visible = bool(visible)

    def update(self, cols: dict, *, phi: float | None = None, stance: bool | None = None) -> None:
        """Refresh plots from columns ``t``, ``theta_h_hip``, ``theta_hip``, ``theta_hat_hip``, ``tau_h_hip``, ... (decimated already)."""
        t = np.asarray(cols["t"], dtype=float)
        if t.size < 2:
            return
        nan = lambda a: np.where(np.isfinite(a), a, np.nan)  # noqa: E731
        for j, plot in self.plots.items():
            plot.data = (t, nan(np.asarray(cols[f"theta_h_{j}"])), nan(np.asarray(cols[f"theta_{j}"])), nan(np.asarray(cols[f"theta_hat_{j}"])))
        self.torque_plot.data = (t, nan(np.asarray(cols["tau_h_hip"])), nan(np.asarray(cols["tau_h_knee"])))
        if phi is not None:
            pct = 100.0 * (phi % (2 * math.pi)) / (2 * math.pi)
            phase = "stance" if stance else "swing"
            self.readout.content = f"**gait** {pct:5.1f} % of the cycle from heel strike · **{phase}** · speed {self.speed.value:.2f} m/s"


def add_two_link_gui(server, *, on_speed: Callable[[float], None] | None = None, speed: float = 1.0, window: float = 10.0) -> TwoLinkGuiHandle:
    """Add the two-link controls and plots to ``server.gui``.

    Args:
        on_speed: called with the new walking speed (m/s) when the slider moves
            (simulation only; e.g. ``lambda v: pilot.set_speed(v, t_now)`` in the engine).
    """
    import viser.uplot as uplot

    from sim.gait import SPEED_RANGE

    gui = server.gui
    with gui.add_folder("Walking (two-link)") as folder:
        sl = gui.add_slider("walking speed (m/s)", min=max(0.4, SPEED_RANGE[0]), max=min(1.2, SPEED_RANGE[1]), step=0.05, initial_value=speed, hint="pilot's walking speed; cadence follows (sim.gait)")
        readout = gui.add_markdown("**gait** —")
    if on_speed is not None:
        sl.on_update(lambda event: on_speed(float(sl.value)))
    n = int(window * 50)
    empty = tuple(np.zeros(n) for _ in range(4))
    plots = {}
    for j in ("hip", "knee"):
        plots[j] = gui.add_uplot(
            empty,
            (
                uplot.Series(label="t (s)"),
                uplot.Series(label=f"θ_h {j}", stroke="#969696", width=2),
                uplot.Series(label=f"θ {j}", stroke="#1f77b4", width=2),
                uplot.Series(label=f"θ̂_h {j}", stroke="#ff7f0e", width=1.5, dash=(6.0, 4.0)),
            ),
            title=f"{j} flexion (rad)",
            scales={"x": uplot.Scale(time=False, auto=True)},
            legend=uplot.Legend(show=True),
            aspect=1.6,
        )
    torque = gui.add_uplot(
        tuple(np.zeros(n) for _ in range(3)),
        (uplot.Series(label="t (s)"), uplot.Series(label="τ_h hip", stroke="#d62728", width=2), uplot.Series(label="τ_h knee", stroke="#9467bd", width=2)),
        title="interaction torque (N·m)",
        scales={"x": uplot.Scale(time=False, auto=True)},
        legend=uplot.Legend(show=True),
        aspect=1.6,
    )
    return TwoLinkGuiHandle(sl, readout, plots, torque, folder)

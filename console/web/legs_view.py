"""Drawing the walking legs in the viser view, from their URDF: one or more hip + knee chains.

What the console's :class:`~console.web.view.ConsoleView` calls for a walking
trial (two-link, bilateral; the leg registry, ``sim.legs``):

- :func:`add_legs` adds three copies of every chain of the leg's URDF (pilot
  ghost, exoskeleton, prediction) as nested frames -- hip joint, thigh box,
  knee joint, shank box -- with lengths, widths, joint origins and axes read
  from the URDF (``backend/assets/urdf``).  :meth:`LegsHandle.update` poses them
  from joint angles in the leg's joint order.
- :func:`add_joint_gui` adds per-joint plots (theta_h, theta, theta_hat), an
  interaction-torque plot of every joint and, once per view, the walking
  folder (walking-speed slider, gait readout).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from backend.assets import asset_path

__all__ = [
    "URDF_PATH",
    "LegGeometry",
    "read_leg_geometry",
    "link_poses",
    "LegsHandle",
    "add_legs",
    "JointGuiHandle",
    "add_joint_gui",
    "read_chains",
    "LEG_STYLES",
]

URDF_PATH = asset_path("urdf", "leg_two_link.urdf")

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
    hip_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _floats(text: str | None) -> tuple[float, ...]:
    return tuple(float(v) for v in (text or "").split())


def read_chains(path: str | Path) -> list[tuple[str, LegGeometry]]:
    """Every hip + knee chain of a URDF: ``(prefix, geometry)``, prefixes from the joint names (``""``, ``"left_"``)."""
    root = ET.parse(path).getroot()
    prefixes = [j.get("name")[: -len("hip")] for j in root.iter("joint") if j.get("name", "").endswith("hip")]
    return [(pre, read_leg_geometry(path, prefix=pre)) for pre in prefixes]


def read_leg_geometry(path: str | Path = URDF_PATH, *, prefix: str = "") -> LegGeometry:
    """Read link lengths, widths, joint axes, the hip's origin and masses of one chain (joints ``<prefix>hip``, ``<prefix>knee``)."""
    root = ET.parse(path).getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    links = {l.get("name"): l for l in root.iter("link")}

    def box(link: str) -> tuple[float, float, float]:
        return _floats(links[link].find("visual/geometry/box").get("size"))

    def axis(j: str) -> tuple[float, float, float]:
        return _floats(joints[j].find("axis").get("xyz"))

    pre = prefix
    thigh, shank = box(pre + "thigh"), box(pre + "shank")
    masses = {n[len(pre) :]: float(l.find("inertial/mass").get("value")) for n, l in links.items() if l.find("inertial") is not None and n.startswith(pre)}
    return LegGeometry(
        thigh_length=thigh[2],
        shank_length=shank[2],
        width=thigh[0],
        hip_axis=axis(pre + "hip"),
        knee_axis=axis(pre + "knee"),
        knee_offset=_floats(joints[pre + "knee"].find("origin").get("xyz")),
        masses=masses,
        hip_origin=_floats(joints[pre + "hip"].find("origin").get("xyz")),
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


class LegsHandle:
    """The three drawn copies (pilot, exoskeleton, prediction) of every chain; :meth:`update` poses them.

    ``_hips[name]`` / ``_knees[name]`` are the first chain's frames; ``chains`` holds every chain's.
    """

    def __init__(self, server, chains: list) -> None:
        self.server = server
        self.chains = chains  # [(geometry, {name: hip frame}, {name: knee frame})]
        self.geom = chains[0][0]
        self._hips = chains[0][1]
        self._knees = chains[0][2]

    def update(self, theta_h, theta, theta_hat) -> None:
        """Pose pilot, exoskeleton and prediction from joint angles in the leg's order (hip, knee per chain; rad)."""
        with self.server.atomic():
            for name, x in (("pilot", theta_h), ("exo", theta), ("pred", theta_hat)):
                x = np.asarray(x, dtype=float).reshape(-1)
                for k, (g, hips, knees) in enumerate(self.chains):
                    if name not in hips:
                        continue
                    hips[name].wxyz = _quat(g.hip_axis, float(x[2 * k]))
                    knees[name].wxyz = _quat(g.knee_axis, float(x[2 * k + 1]))

    def set_visible(self, visible: bool) -> None:
        """Show or hide every drawn leg (a frame's visibility hides its children)."""
        for _, hips, _ in self.chains:
            for h in hips.values():
                h.visible = bool(visible)

    def remove(self) -> None:
        for _, hips, knees in self.chains:
            for h in (*knees.values(), *hips.values()):
                h.remove()


def add_legs(server, urdf: str | Path = URDF_PATH, *, prefix: str = "/two_link", legs=("pilot", "exo", "pred")) -> LegsHandle:
    """Add pilot / exoskeleton / predicted legs (every chain of ``urdf``) to ``server.scene`` (boxes from the URDF)."""
    s = server.scene
    chains = []
    for pre, geom in read_chains(urdf):
        hips, knees = {}, {}
        root = f"{prefix}/{pre.rstrip('_')}" if pre else prefix
        ox, oy, oz = geom.hip_origin
        for name in legs:
            color, opacity, wscale, dy = LEG_STYLES[name]
            w = geom.width * wscale
            hip = s.add_frame(f"{root}/{name}", show_axes=False, position=(ox, oy + dy, oz))
            s.add_box(f"{root}/{name}/thigh", color=color, dimensions=(w, w, geom.thigh_length), position=(0.0, 0.0, -0.5 * geom.thigh_length), opacity=opacity)
            knee = s.add_frame(f"{root}/{name}/knee", show_axes=False, position=geom.knee_offset)
            s.add_box(f"{root}/{name}/knee/shank", color=color, dimensions=(w, w, geom.shank_length), position=(0.0, 0.0, -0.5 * geom.shank_length), opacity=opacity)
            hips[name], knees[name] = hip, knee
        chains.append((geom, hips, knees))
    return LegsHandle(server, chains)


class JointGuiHandle:
    """Per-joint plots and the interaction-torque plot of one leg, with the (shared) walking-speed slider and gait readout."""

    def __init__(self, speed, readout, plots: dict, torque_plot, folder=None) -> None:
        self.speed = speed
        self.readout = readout
        self.plots = plots
        self.torque_plot = torque_plot
        self.folder = folder

    def set_visible(self, visible: bool) -> None:
        """Show or hide this leg's plots (and the walking folder, when this handle owns it)."""
        for h in (self.folder, *self.plots.values(), self.torque_plot):
            if h is not None:
                h.visible = bool(visible)

    def update(self, cols: dict, *, phi: float | None = None, stance: bool | None = None) -> None:
        """Refresh plots from columns ``t``, ``theta_h_<joint>``, ``theta_<joint>``, ``theta_hat_<joint>``, ``tau_h_<joint>`` (decimated already)."""
        t = np.asarray(cols["t"], dtype=float)
        if t.size < 2:
            return
        nan = lambda a: np.where(np.isfinite(a), a, np.nan)  # noqa: E731
        for j, plot in self.plots.items():
            plot.data = (t, nan(np.asarray(cols[f"theta_h_{j}"])), nan(np.asarray(cols[f"theta_{j}"])), nan(np.asarray(cols[f"theta_hat_{j}"])))
        self.torque_plot.data = (t, *(nan(np.asarray(cols[f"tau_h_{j}"])) for j in self.plots))
        if phi is not None:
            pct = 100.0 * (phi % (2 * math.pi)) / (2 * math.pi)
            phase = "stance" if stance else "swing"
            self.readout.content = f"**gait** {pct:5.1f} % of the cycle from heel strike · **{phase}** · speed {self.speed.value:.2f} m/s"


_JOINT_COLORS = ("#d62728", "#9467bd", "#2ca02c", "#8c564b", "#e377c2", "#17becf")


def add_joint_gui(
    server,
    *,
    joints: tuple[str, ...] = ("hip", "knee"),
    on_speed: Callable[[float], None] | None = None,
    speed: float = 1.0,
    window: float = 10.0,
    shared: JointGuiHandle | None = None,
) -> JointGuiHandle:
    """Add a walking leg's plots (one per joint, and the torques) to ``server.gui``.

    Args:
        joints: the leg's joint names (the registry's order).
        on_speed: called with the new walking speed (m/s) when the slider moves
            (simulation only; e.g. ``lambda v: pilot.set_speed(v, t_now)`` in the engine).
        shared: the handle of another walking leg whose walking folder (slider,
            readout) this leg shares; None: add the folder.
    """
    import viser.uplot as uplot

    from sim.gait import SPEED_RANGE

    gui = server.gui
    folder = None
    if shared is None:
        with gui.add_folder("Walking") as folder:
            sl = gui.add_slider("walking speed (m/s)", min=max(0.4, SPEED_RANGE[0]), max=min(1.2, SPEED_RANGE[1]), step=0.05, initial_value=speed, hint="pilot's walking speed; cadence follows (sim.gait)")
            readout = gui.add_markdown("**gait** —")
        if on_speed is not None:
            sl.on_update(lambda event: on_speed(float(sl.value)))
    else:
        sl, readout = shared.speed, shared.readout
    n = int(window * 50)
    empty = tuple(np.zeros(n) for _ in range(4))
    plots = {}
    for j in joints:
        label = j.replace("_", " ")
        plots[j] = gui.add_uplot(
            empty,
            (
                uplot.Series(label="t (s)"),
                uplot.Series(label=f"θ_h {label}", stroke="#969696", width=2),
                uplot.Series(label=f"θ {label}", stroke="#1f77b4", width=2),
                uplot.Series(label=f"θ̂_h {label}", stroke="#ff7f0e", width=1.5, dash=(6.0, 4.0)),
            ),
            title=f"{label} flexion (rad)",
            scales={"x": uplot.Scale(time=False, auto=True)},
            legend=uplot.Legend(show=True),
            aspect=1.6,
        )
    torque = gui.add_uplot(
        tuple(np.zeros(n) for _ in range(len(joints) + 1)),
        (uplot.Series(label="t (s)"), *(uplot.Series(label=f"τ_h {j.replace('_', ' ')}", stroke=_JOINT_COLORS[i % len(_JOINT_COLORS)], width=2) for i, j in enumerate(joints))),
        title="interaction torque (N·m)",
        scales={"x": uplot.Scale(time=False, auto=True)},
        legend=uplot.Legend(show=True),
        aspect=1.6,
    )
    return JointGuiHandle(sl, readout, plots, torque, folder)

"""The viser view: 3D legs, uPlot plots, status, gain sliders and trial controls.

Threading: viser runs its own server thread; GUI callbacks run in viser's
threads and call the :class:`~console.live.runtime.Runtime` (never the engine
directly).  A view thread at ``fps`` reads the newest samples from the
runtime's history and updates the scene inside ``server.atomic()``; the plots
(uPlot arrays of the last ``window`` seconds, decimated) and the status text
update at lower rates.  viser is never touched from the engine process.

Sliders and the API share the runtime's gain store: a change from any source
is an event, and the view sets every slider to the store's value, so all
browser clients and the API agree.

Two legs: with the simulated plant the view also builds the two-link HUALEX
leg (:mod:`console.web.legs_view`: pilot, exoskeleton and predicted legs from
the URDF, per-joint plots, gait phase / stance readout, walking-speed slider)
and shows whichever leg the running (or last) trial drives
(:attr:`Runtime.active_leg`), hiding the other one.
"""

from __future__ import annotations

import threading

import numpy as np
import viser
import viser.uplot as uplot

from backend.gains import Gains
from backend.params import ParameterError, spec
from console.live.runtime import CONTROLLERS, LEGS, Conflict, Event, Runtime
from sim.legs import LEGS as _REGISTRY
from sim.legs import leg_spec

__all__ = ["ConsoleView"]

from console.security import Security

from ._view_access import ViewAccess
from ._view_safety import LargeChangeGuard, ViewSafety
WALKING_LEGS = tuple(spec for spec in _REGISTRY.values() if spec.n_joints > 1)
"""The legs drawn from their URDF chains (every multi-joint leg of the registry)."""

from ._view_frame import ViewFrames
from ._view_style import (
    CAMERAS,
    COLORS,
    LABELS,
    TWO_LINK_ONLY,
    _slider_range,
)


class ConsoleView(ViewFrames, ViewAccess, ViewSafety):
    """The operator's browser view, served by viser on ``host:port``.

    Args:
        runtime: the console runtime (started).
        host: bind address (127.0.0.1 by default).
        port: viser port.
        fps: scene update rate (Hz); the plots update at ~5 Hz, the status at ~4 Hz.
        window: seconds shown in the plots.
        security: tokens, allowlists and control lease shared with the API (console.security);
            default: new random tokens (no browser can connect: closed until configured).
        confirm_factor: a slider change larger than this factor (or from / to 0) asks for confirmation.
    """

    def __init__(self, runtime: Runtime, *, host: str = "127.0.0.1", port: int = 8080, fps: float = 20.0, window: float = 10.0, catalog=None, security: Security | None = None, confirm_factor: float = 2.0) -> None:
        self.rt = runtime
        self.catalog = catalog
        """The console's :class:`console.catalog.CatalogLink` (presets, warm/cold predictor), or None."""
        self.catalog_gui = None
        self._init_access(security, host)
        self.large_change = LargeChangeGuard(confirm_factor)
        """Slider changes above ``confirm_factor`` x ask for confirmation."""
        self.host, self.port = host, port
        self.fps = fps
        self.window = window
        self.server: viser.ViserServer | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sliders: dict[str, viser.GuiSliderHandle] = {}
        self._events_dirty = True
        self.frames = 0
        # plots at ~5 Hz, status at ~4 Hz: a browser without a GPU must keep up
        self._plot_every = max(1, round(fps / 5.0))
        self._status_every = max(1, round(fps / 4.0))
        self.plot_rate = 25.0
        """Points per second in the plots."""
        self.walk_legs: dict = {}
        """Drawn walking legs by leg name (:class:`console.web.legs_view.LegsHandle`; simulated plant only)."""
        self.walk_gui: dict = {}
        """Per-joint plots (and the shared walking folder) by leg name (:class:`console.web.legs_view.JointGuiHandle`)."""
        self.shown_leg: str | None = None
        """The leg the view shows now (a leg of the registry, sim.legs)."""

    @property
    def two_legs(self):
        """The two-link leg's drawn legs."""
        return self.walk_legs.get("two-link")

    @property
    def two_gui(self):
        """The two-link leg's plots and the walking folder."""
        return self.walk_gui.get("two-link")

    # -- lifecycle -------------------------------------------------------------
    def start(self) -> "ConsoleView":
        self.server = self._serve()
        self.port = self.server.get_port()
        self._build_scene()
        self._build_gui()
        self._show_leg(self.rt.active_leg)
        self.rt.subscribe(self._on_event)
        self._thread = threading.Thread(target=self._loop, name="mipexo-view", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self.rt.unsubscribe(self._on_event)
        if self._thread is not None:
            self._thread.join(2.0)
        if self.server is not None:
            self.server.stop()

    @property
    def url(self) -> str:
        """The view's address, without the token (``security.url(view.url + "/")`` adds it)."""
        return f"{self.security.scheme}://{self.host}:{self.port}"

    # -- scene -----------------------------------------------------------------
    def _build_scene(self) -> None:
        s = self.server.scene
        s.set_up_direction("+z")
        # cheap to render: a browser without a GPU (software WebGL) redraws on every update
        s.configure_default_lights(enabled=False, cast_shadow=False)
        s.configure_environment_map(hdri=None)
        s.add_light_ambient("/light/ambient", intensity=1.2)
        s.add_light_directional("/light/key", intensity=1.5, cast_shadow=False, wxyz=(0.92, -0.38, 0.0, 0.0))
        s.add_grid("/grid", width=2.0, height=2.0, plane="xz", position=(0.0, 0.05, -0.5), cell_size=0.1)
        s.add_icosphere("/hip", radius=0.03, color=(60, 60, 60))
        L = 0.43
        if self.rt.plant == "sim":
            from sim.rig_like import preset

            L = preset(self.rt.preset)[0].length
        self.leg_length = L
        self.legs = {}
        for name, opacity, width, dy in (("pilot", 0.35, 0.05, 0.04), ("exo", None, 0.04, 0.0), ("pred", 0.45, 0.03, -0.04)):
            frame = s.add_frame(f"/legs/{name}", show_axes=False, position=(0.0, dy, 0.0))
            s.add_box(
                f"/legs/{name}/link",
                color=COLORS[name],
                dimensions=(width, width, L),
                position=(0.0, 0.0, -L / 2),
                opacity=opacity,
                cast_shadow=False,
                receive_shadow=False,
            )
            self.legs[name] = frame
        if self.rt.plant == "sim":
            from backend.assets import asset_path

            from .legs_view import add_legs

            for leg in WALKING_LEGS:
                self.walk_legs[leg.name] = add_legs(self.server, asset_path("urdf", leg.urdf), prefix="/" + leg.name.replace("-", "_"))
        cam = self.server.initial_camera
        cam.position, cam.look_at = CAMERAS[self.rt.active_leg]
        cam.up = (0.0, 0.0, 1.0)
        # the torque arrow rides on the exoskeleton link: in the link's frame +theta is -x
        self._arm = 0.7 * L
        self.arrow = s.add_arrows(
            "/legs/exo/tau_h",
            points=np.array([[[0.0, 0.0, -self._arm], [-0.001, 0.0, -self._arm]]], dtype=np.float32),
            colors=COLORS["tau"],
            shaft_radius=0.006,
            head_radius=0.015,
            head_length=0.02,
        )

    # -- GUI ---------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        rt = self.rt
        gui.configure_theme(control_width="large", dark_mode=False)
        self._add_safety_bar(gui)  # E-stop first, then the fault banner
        self.banner = gui.add_markdown("")
        """Faults the operator must see: engine_lost, recording_failed (cleared by an engine restart)."""
        self.status_md = gui.add_markdown("starting ...")
        gui.add_markdown("legs: <span style='color:#969696'>■ pilot (ghost)</span> · <span style='color:#1f77b4'>■ exoskeleton</span> · <span style='color:#ff7f0e'>■ predicted</span> · <span style='color:#d62728'>→ τ_h</span>")
        n = int(self.window * 25)
        empty = tuple(np.zeros(n) for _ in range(4))
        self.angle_plot = gui.add_uplot(
            empty,
            (
                uplot.Series(label="t (s)"),
                uplot.Series(label="θ_h", stroke="#969696", width=2),
                uplot.Series(label="θ", stroke="#1f77b4", width=2),
                uplot.Series(label="θ̂_h", stroke="#ff7f0e", width=1.5, dash=(6.0, 4.0)),
            ),
            title="angles (rad)",
            scales={"x": uplot.Scale(time=False, auto=True)},
            legend=uplot.Legend(show=True),
            aspect=1.6,
        )
        self.torque_plot = gui.add_uplot(
            empty,
            (
                uplot.Series(label="t (s)"),
                uplot.Series(label="τ_h", stroke="#d62728", width=2),
                uplot.Series(label="τ̂_h", stroke="#ff7f0e", width=1.5),
                uplot.Series(label="τ_c", stroke="#2ca02c", width=1.5),
            ),
            title="torques (N·m)",
            scales={"x": uplot.Scale(time=False, auto=True)},
            legend=uplot.Legend(show=True),
            aspect=1.6,
        )

        with gui.add_folder("Trial"):
            self.controller = gui.add_dropdown("Controller", CONTROLLERS, initial_value=rt.controller, hint="MIP or SAC; switchable during a trial")
            self.leg = gui.add_dropdown("Leg", LEGS if rt.plant == "sim" else ("1dof",), initial_value=rt.leg, hint="leg of the next trial: 1dof (knee), two-link (hip + knee, walking), bilateral (both legs)")
            self.pilot = gui.add_dropdown("Pilot", rt.pilots, initial_value=rt.pilot, hint="pilot trajectory of the next 1-DOF trial (the walking legs walk)")
            self.start_btn = gui.add_button("Start trial", color="green")
            self.stop_btn = gui.add_button("Stop trial")
            self.record = gui.add_checkbox("Record", initial_value=rt.record, hint="write one .rrd per trial")
            self.reset_btn = gui.add_button("Reset e-stop", hint="clear the fault latch (no trial running)")
            self.restart_btn = gui.add_button("Restart engine", color="orange", hint="after engine_lost: a fresh engine, idle, no fault")
            self.note = gui.add_text("Note", initial_value="")
            self.mark_btn = gui.add_button("Mark event")
            self._add_access_gui(gui)
        with gui.add_folder("Gains"):
            for name, md in spec(Gains):
                if md.get("live"):
                    self._add_slider(name, md, rt.gains)
        if rt.plant == "sim":
            with gui.add_folder("Simulation"):
                for name, md in spec(type(rt.sim.current)):
                    if md.get("live") and name not in TWO_LINK_ONLY:
                        self._add_slider(name, md, rt.sim)
            self._build_walking_gui()
        if self.catalog is not None:
            from ..catalog._view import add_catalog_gui

            self.catalog_gui = add_catalog_gui(self.server, rt, self.catalog, say=self._say)
        self.message = gui.add_markdown("")
        with gui.add_folder("Events", expand_by_default=False):
            self.events_md = gui.add_markdown("")
        self.controller.on_update(self._on_controller)
        self.pilot.on_update(self._on_pilot)
        self.leg.on_update(self._on_leg)
        self.start_btn.on_click(lambda e: self._guard(lambda: rt.start_trial(**self._trial_choice(), source=self._who(e))))
        self.stop_btn.on_click(lambda e: self._guard(lambda: rt.stop_trial(source=self._who(e))))
        self.estop_btn.on_click(lambda e: self._guard(lambda: rt.estop(source=self._who(e))))
        self.reset_btn.on_click(lambda e: self._guard(lambda: rt.reset_fault(source=self._who(e))))
        self.restart_btn.on_click(lambda e: self._guard(lambda: rt.restart_engine(source=self._who(e))))
        self.record.on_update(self._on_record)
        self.mark_btn.on_click(lambda e: self._guard(lambda: rt.mark(self.note.value, source=self._who(e))))

    def _build_walking_gui(self) -> None:
        """The walking folder (walking-speed slider, gait readout) and every walking leg's per-joint plots (console.web.legs_view)."""
        from .legs_view import add_joint_gui

        rt = self.rt
        shared = None
        for leg in WALKING_LEGS:
            self.walk_gui[leg.name] = shared_or = add_joint_gui(self.server, joints=leg.joints, speed=float(rt.sim.current.speed), window=self.window, shared=shared)
            shared = shared or shared_or
        sl = shared.speed
        self.sliders["speed"] = sl

        @sl.on_update
        def _(event) -> None:
            if event.client is None:  # set by the view itself (a change from elsewhere)
                return
            self._who(event)
            v = round(float(sl.value), 6)
            if rt.sim.current.speed == v:
                return
            try:
                rt.sim.update("slider", speed=v)
            except ParameterError as exc:
                self._say(f"**rejected:** {exc}")
                sl.value = float(rt.sim.current.speed)

    def _trial_choice(self) -> dict:
        leg = self.leg.value
        if leg_spec(leg).n_joints > 1:
            return {"controller": self.controller.value, "leg": leg}
        return {"controller": self.controller.value, "pilot": self.pilot.value, "leg": leg}

    def _show_leg(self, leg: str) -> None:
        """Show one leg with its plots; hide the others."""
        if leg not in self.walk_legs:
            leg = "1dof"
        if leg == self.shown_leg:
            return
        walking = leg != "1dof"
        with self.server.atomic():
            for frame in self.legs.values():
                frame.visible = not walking
            self.angle_plot.visible = not walking
            self.torque_plot.visible = not walking
            for name, handle in self.walk_legs.items():
                handle.set_visible(name == leg)
            for name, handle in self.walk_gui.items():
                handle.set_visible(name == leg)
            shared = next(iter(self.walk_gui.values()), None)
            if shared is not None and shared.folder is not None:
                shared.folder.visible = walking
        if self.shown_leg is not None:  # a leg switch: point every client's camera at it
            pos, look = CAMERAS.get(leg, CAMERAS["1dof"])
            for client in self.server.get_clients().values():
                try:
                    client.camera.position, client.camera.look_at = pos, look
                except Exception:
                    pass
        self.shown_leg = leg

    def _add_slider(self, name: str, md: dict, store) -> None:
        lo, hi, step = _slider_range(md)
        value = float(getattr(store.current, name))
        sl = self.server.gui.add_slider(LABELS.get(name, name), min=lo, max=hi, step=step, initial_value=min(hi, max(lo, value)), hint=md.get("doc"))
        self.sliders[name] = sl

        @sl.on_update
        def _(event, name=name, store=store, sl=sl) -> None:
            if event.client is None:  # set by the view itself (a change from elsewhere)
                return
            self._who(event)
            v = float(sl.value)
            old = float(getattr(store.current, name))
            if old == v:
                return
            ask = self.large_change.check(event.client_id, name, old, v, hi - lo)
            if ask is not None:  # held: undo in the browser, ask once
                sl.value = old
                event.client.add_notification("confirm", ask, auto_close_seconds=8.0, color="orange")
                return
            try:
                self.rt.require_engine()  # not while the engine is gone: a slider that moves must act
                store.update("slider", **{name: v})
            except (ParameterError, Conflict) as exc:
                self._say(f"**rejected:** {exc}")
                sl.value = float(getattr(store.current, name))

    def _guard(self, fn) -> None:
        try:
            fn()
            self._say("")
        except (Conflict, ParameterError, RuntimeError) as exc:
            self._say(f"**refused:** {exc}")

    def _say(self, text: str) -> None:
        self.message.content = text

    def _on_controller(self, event) -> None:
        if event.client is None:
            return
        self._guard(lambda: self.rt.set_controller(self.controller.value, source=self._who(event)))

    def _on_pilot(self, event) -> None:
        if event.client is None:
            return
        self._guard(lambda: self.rt.set_pilot(self.pilot.value, source=self._who(event)))

    def _on_leg(self, event) -> None:
        if event.client is None:
            return
        self._guard(lambda: self.rt.set_leg(self.leg.value, source=self._who(event)))

    def _on_record(self, event) -> None:
        if event.client is None:
            return
        self._guard(lambda: self.rt.set_record(self.record.value, source=self._who(event)))

    def _on_event(self, ev: Event) -> None:
        """Runtime events (any thread): keep every client's controls equal to the shared state."""
        if ev.kind in ("gain", "sim"):
            store = self.rt.gains if ev.kind == "gain" else self.rt.sim
            for c in ev.data.get("changes", []):
                sl = self.sliders.get(c["name"])
                if sl is not None:
                    sl.value = float(getattr(store.current, c["name"]))
        elif ev.kind in ("controller", "trial"):
            self.controller.value = self.rt.controller
            self.pilot.value = self.rt.pilot
            self.leg.value = self.rt.active_leg if self.rt.plant == "sim" else "1dof"
        elif ev.kind == "record":
            self.record.value = self.rt.record
        elif ev.kind == "control":
            self._announce_control(ev.text)
        if ev.kind == "recording_failed" or ev.data.get("fault") == "engine_lost":
            what = "ENGINE LOST" if ev.kind == "fault" else "RECORDING FAILED"
            self.banner.content = f"<div style='background:#d62728;color:white;padding:6px'><b>{what}</b>: {ev.text}</div>"
        elif ev.kind == "engine":
            self.banner.content = ""
        self._events_dirty = True

"""The view's update loop: the scene, the plots and the status line, at their own rates (the view thread)."""

from __future__ import annotations

import math
import time

import numpy as np

from sim.legs import LEG_NAMES, leg_spec

from ._view_style import ARROW_M_PER_NM, _quat_y

__all__ = ["ViewFrames"]


class ViewFrames:
    """The per-frame part of :class:`~console.web.view.ConsoleView` (reads the runtime's history, writes viser)."""

    # -- update loop -----------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.fps
        next_t = time.monotonic()
        k = 0
        while not self._stop.is_set():
            try:
                self._frame(k)
            except Exception as exc:  # a view glitch must not end the view
                self._say(f"view error: {exc}")
            k += 1
            next_t += period
            delay = next_t - time.monotonic()
            if delay < 0:
                next_t = time.monotonic()
                delay = 0
            self._stop.wait(delay)

    def _frame(self, k: int) -> None:
        rt = self.rt
        self._show_leg(rt.active_leg)
        last = rt.history.last(1)
        leg = self.shown_leg
        walking = leg != "1dof"
        if len(last) and walking:
            r = last[0]
            desc = leg_spec(leg)
            if int(r["leg"]) == LEG_NAMES.index(leg):
                js = desc.joints
                self.walk_legs[leg].update(
                    [float(r[f"theta_h_{j}"]) for j in js],
                    [float(r[f"theta_{j}"]) for j in js],
                    [float(r[f"theta_hat_{j}"]) for j in js],
                )
                self.frames += 1
        elif len(last):
            r = last[0]
            live = rt.trial is not None
            if live != getattr(self, "_arrow_live", None):  # the torque arrow only while a trial runs (no stale arrow)
                self.arrow.visible = live
                self._arrow_live = live
            th = float(r["theta"])
            tau = float(r["tau_h"]) if math.isfinite(float(r["tau_h"])) else 0.0
            arm = self._arm
            length = ARROW_M_PER_NM * tau
            if abs(length) < 1e-3:
                length = math.copysign(1e-3, length if length else 1.0)
            pts = np.array([[[0.0, 0.0, -arm], [-length, 0.0, -arm]]], dtype=np.float32)
            with self.server.atomic():
                self.legs["pilot"].wxyz = _quat_y(float(r["theta_h"]))
                self.legs["exo"].wxyz = _quat_y(th)
                self.legs["pred"].wxyz = _quat_y(float(r["theta_hat"]))
                self.arrow.points = pts
            self.frames += 1
        if k % self._plot_every == 0:
            self._plots()
        if k % self._status_every == 0:
            self._status()
        if self._events_dirty:
            self._events_dirty = False
            lines = [f"- {time.strftime('%H:%M:%S', time.localtime(e.time))} **{e.kind}** {e.source}: {e.text}" for e in list(rt.events)[-10:]]
            self.events_md.content = "\n".join(reversed(lines)) or "(none)"

    def _plots(self) -> None:
        rt = self.rt
        trial = rt.trial
        if trial is None:  # idle: no stale plots (a new browser sees an empty plot, not the last trial frozen)
            if not getattr(self, "_plots_clear", False):
                empty = tuple(np.zeros(0) for _ in range(4))
                self.angle_plot.data = empty
                self.torque_plot.data = empty
                self._plots_clear = True
            return
        n = int(self.window * rt.rate)
        h = rt.history.last(n)
        h = h[h["trial"] == trial["number"]]  # this trial's samples only: cleared at every trial start
        if len(h) < 2:
            return
        self._plots_clear = False
        step = max(1, int(rt.rate / self.plot_rate))
        h = h[::step]
        leg = self.shown_leg
        if leg != "1dof":
            h = h[h["leg"] == LEG_NAMES.index(leg)]
            if len(h) >= 2:
                r = h[-1]
                phase = float(r["gait_phase"]) if math.isfinite(float(r["gait_phase"])) else float(r["phi"])
                self.walk_gui[leg].update(h, phi=phase, stance=bool(r["stance"] > 0.5))
            return
        t = h["t"]
        nan = lambda a: np.where(np.isfinite(a), a, np.nan)  # noqa: E731
        self.angle_plot.data = (t, nan(h["theta_h"]), nan(h["theta"]), nan(h["theta_hat"]))
        self.torque_plot.data = (t, nan(h["tau_h"]), nan(h["tau_hat_h"]), nan(h["tau_c"]))

    def _status(self) -> None:
        st = self.rt.status()
        self._update_banner(st)
        loop = st["loop"]
        fault = st["fault"]
        trial = st["trial"]
        rec = st["recording"]
        lines = [
            f"**loop** {loop['rate_hz']:.1f} Hz of {loop['rate_set_hz']:.0f} · p99 error {loop['p99_us']:.0f} µs · overruns {loop['overruns']} · {loop['realtime'] or '?'}",
            f"**fault** {'🔴 ' + fault.upper() + ' (latched)' if fault else '🟢 none'} · **controller** {st['controller'].upper()} · **leg** {st.get('leg', '1dof')}",
            f"**trial** {trial['id'] + ' · ' + format(st['trial_time'], '.1f') + ' s' if trial else '—'}",
            f"**control** {self._control_text()}",
            f"**recording** {rec['id'] + '.rrd · ' + str(rec['ticks_kept']) + ' ticks, ' + str(rec['ticks_lost']) + ' lost' if rec else ('armed' if st['record'] else 'off')}",
        ]
        if not st["engine_alive"]:
            lines.insert(0, "**ENGINE PROCESS NOT RUNNING**")
        can = st.get("can")
        if can:  # one line: frames the host and the rig rejected, by kind
            h, r = can["rejected"]["host"], can["rejected"]["rig"]
            lines.append(f"**CAN rejects** host: auth {h['auth']} · replay {h['replay']} · stale {h['stale']} · malformed {h['malformed']} — rig: auth {r['auth']} · replay {r['replay']} · malformed {r['malformed']}")
        self.status_md.content = "  \n".join(lines)
        if getattr(self, "catalog_gui", None) is not None:  # session, presets, warm/cold predictor
            self.catalog_gui.refresh()

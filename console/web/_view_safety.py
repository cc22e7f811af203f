"""The top of the operator's panel: the E-stop first, then a latched-fault banner with the one action that clears it.

A mixin of :class:`~console.web.view.ConsoleView`.  The E-stop is the panel's
first element, so it is on screen when the page opens at every window size
down to a 1280x720 laptop and a tablet (``tests/test_view_screen.py``).  While
a fault is latched a red, panel-wide banner says what happened in words and
offers *Stop trial and reset*, which asks once for confirmation (a second
click within :data:`CONFIRM_S` seconds).
"""

from __future__ import annotations

import html
import time

__all__ = ["ViewSafety", "FAULT_WORDS", "CONFIRM_S"]

CONFIRM_S = 10.0
"""A confirming second click must come within this many seconds."""

FAULT_WORDS = {
    "estop": "the E-stop was pressed",
    "torque_limit": "the commanded torque exceeded the limit",
    "velocity_limit": "the joint moved faster than the limit",
    "position_limit": "the joint left its allowed range",
    "nonfinite": "a value became NaN or infinite",
    "plant_fault": "the plant (simulator or rig) reported a fault",
    "heartbeat_lost": "the engine lost contact with the console",
    "overrun": "the control loop missed its deadlines",
    "plant_status": "the drive reported an error status",
    "controller_error": "the controller raised an error",
    "can_watchdog": "the rig's CAN frames stopped arriving",
    "can_integrity": "corrupt CAN frames arrived from the rig",
    "can_bus_error": "the CAN bus reported an error",
    "can_heartbeat_lost": "the rig stopped hearing the console",
}


class ViewSafety:
    """E-stop, fault banner and the confirmed *Stop trial and reset*."""

    def _add_safety_bar(self, gui) -> None:
        """Call first in ``_build_gui``: these elements head the panel."""
        self.estop_btn = gui.add_button("E-stop", color="red", hint="zero torque, latched until reset; every person present may press it")
        self.fault_banner = gui.add_html("", visible=False)
        self.clear_btn = gui.add_button("Stop trial and reset", color="orange", visible=False, hint="stops the running trial, then clears the latch (asks once)")
        self._armed_at: dict[int, float] = {}
        self._banner_key: tuple | None = None

        @self.clear_btn.on_click
        def _(event) -> None:
            cid = event.client_id
            now = time.monotonic()
            if now - self._armed_at.pop(cid, -1e9) > CONFIRM_S:
                self._armed_at[cid] = now
                if event.client is not None:
                    event.client.add_notification("confirm", f"click 'Stop trial and reset' again within {CONFIRM_S:g} s to stop the trial and clear the fault", auto_close_seconds=CONFIRM_S, color="orange")
                return
            self._guard(lambda: self._stop_and_reset(self._who(event)))

    def _stop_and_reset(self, source: str) -> None:
        if self.rt.trial is not None:
            self.rt.stop_trial(source=source)
        self.rt.reset_fault(source=source)

    def _update_banner(self, st: dict) -> None:
        """Show or hide the banner from ``rt.status()`` (the view's status thread)."""
        fault = st.get("fault")
        key = (fault, st.get("fault_detail"), st.get("trial") is not None)
        if key == self._banner_key:
            return
        self._banner_key = key
        if not fault:
            self.fault_banner.visible = False
            self.clear_btn.visible = False
            return
        words = FAULT_WORDS.get(fault, fault)
        detail = st.get("fault_detail") or ""
        action = "Stop the trial and reset" if st.get("trial") is not None else "Reset"
        self.fault_banner.content = (
            "<div role='alert' style='background:#c92a2a;color:#fff;padding:10px 12px;border-radius:6px;font-size:15px;line-height:1.35;width:100%;box-sizing:border-box'>"
            f"<b>FAULT LATCHED: {html.escape(fault)}</b><br>{html.escape(words)}"
            + (f" ({html.escape(detail)})" if detail and detail != words else "")
            + f"<br>Zero torque, drive disabled. To continue: {action} (button below, asks once).</div>"
        )
        self.fault_banner.visible = True
        self.clear_btn.visible = True


class LargeChangeGuard:
    """A slider change larger than ``factor`` x (or from / to 0) asks for confirmation.

    The change is measured from the value before the current burst of slider
    updates (a drag sends many small steps), so a drag from 100 to 1203 counts
    as 12x.  A refused change is undone and the client told; moving the slider
    to (about) the same value again within :data:`CONFIRM_S` seconds applies it.
    """

    def __init__(self, factor: float = 2.0, *, burst_s: float = 1.0) -> None:
        if not factor > 1.0:
            raise ValueError(f"confirm factor = {factor} is not allowed: must be > 1")
        self.factor = factor
        self.burst_s = burst_s
        self._ref: dict[str, tuple[float, float]] = {}
        self._pending: dict[tuple[int, str], tuple[float, float]] = {}

    def check(self, client_id: int, name: str, current: float, new: float, span: float) -> str | None:
        """None to apply ``new``; else the question to ask (the change is held until confirmed)."""
        now = time.monotonic()
        ref, t_last = self._ref.get(name, (current, -1e9))
        if now - t_last > self.burst_s:
            ref = current
        pend = self._pending.pop((client_id, name), None)
        if pend is not None and now - pend[1] <= CONFIRM_S and abs(new - pend[0]) <= 0.05 * span:
            self._ref[name] = (new, now)  # confirmed: the next steps are measured from here
            return None
        lo, hi = sorted((abs(ref), abs(new)))
        large = (hi > 0 and lo == 0) or (lo > 0 and hi / lo > self.factor)
        if not large:
            self._ref[name] = (ref, now)
            return None
        self._pending[(client_id, name)] = (new, now)
        ratio = f"{hi / lo:.1f}x" if lo > 0 else "from/to 0"
        return f"{name} {ref:g} -> {new:g} is a large change ({ratio}; confirm above {self.factor:g}x): move it there again within {CONFIRM_S:g} s to apply"

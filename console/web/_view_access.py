"""The view's side of console.security: the gated viser server, who acts, refusals, control.

A mixin of :class:`~console.web.view.ConsoleView`, so the view's own code only
calls ``self._serve()``, ``self._who(event)`` and ``self._add_access_gui()``.
"""

from __future__ import annotations

import viser

from console.security import Security, ViserGate

__all__ = ["ViewAccess"]


class ViewAccess:
    """Gate, principal of each GUI event, refusals shown to the client, the control line."""

    security: Security
    gate: ViserGate
    server: viser.ViserServer | None

    def _init_access(self, security: Security | None, host: str) -> None:
        self.security = security if security is not None else Security.create(host=host)
        self.gate = ViserGate(self.security, on_refused=self._on_refused)

    def _serve(self) -> viser.ViserServer:
        """The viser server behind the gate (Host, Origin, token on every request; GUI messages per role)."""
        return self.gate.build(lambda: viser.ViserServer(host=self.host, port=self.port, label="mipexo", verbose=False))

    def _add_access_gui(self, gui) -> None:
        """The *Take control* button; the E-stop is for everyone (call after the E-stop exists)."""
        self.take_btn = gui.add_button("Take control", hint="one operator holds control at a time; taking it over is logged and shown to everyone")
        self.take_btn.on_click(lambda e: self._guard(lambda: self.security.lease.take(self.gate.act(e.client_id))))
        self.gate.observer_may(self.estop_btn)
        self.gate.lease_free(self.take_btn)

    def _who(self, event) -> str:
        """The source name of a GUI event; also sets its principal (role, address) for the events it causes."""
        self.gate.act(None if event is None else event.client_id)
        return "viser" if event is None or event.client is None else f"viser:{event.client_id}"

    def _on_refused(self, client_id: int, who, label: str, reason: str) -> None:
        """The gate refused a GUI change: tell that client (viser's event loop)."""
        client = self.server.get_clients().get(client_id) if self.server is not None else None
        if client is not None:
            client.add_notification("refused", f"{label}: {reason}", auto_close_seconds=8.0, color="red")

    def _announce_control(self, text: str) -> None:
        """A change of control is shown to every client."""
        if self.server is None:
            return
        for client in self.server.get_clients().values():
            try:
                client.add_notification("control", text, auto_close_seconds=10.0)
            except Exception:
                pass

    def _control_text(self) -> str:
        h = self.security.lease.status()["holder"]
        return "free (the first operator action takes it)" if not h else f"{h['role']} {h['client']} ({h['agent']})"

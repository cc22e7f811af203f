"""The viser gate: the console's Host, Origin and token checks on viser's own port.

viser 1.1 serves its page and its WebSocket from one ``websockets`` server and
checks neither ``Origin`` nor any token.  The gate adds them without forking
viser, in two places that viser's code looks up at run time:

1. **The handshake.**  While :meth:`ViserGate.build` constructs the
   ``ViserServer``, ``websockets.asyncio.server.serve`` is wrapped for calls made
   from ``viser.infra._infra`` (and only during that construction, under a lock):
   the wrapper puts :meth:`ViserGate._process_request` in front of viser's own
   HTTP handler and adds the TLS context.  Every HTTP request and every
   WebSocket handshake then passes the Host and Origin allowlists and needs a
   token (the cookie that ``?token=`` left, or a Bearer header); a refused
   handshake never opens, so a client without the token sees nothing.
   ``build`` fails closed: if the wrapper was not called (viser changed), it
   raises instead of serving an open view.
2. **The messages.**  Every GUI callback viser runs in its thread pool runs
   with its client's principal (:func:`~console.security.current_principal`).
   Incoming GUI messages are filtered per client before
   viser dispatches them: an observer may press only the elements allowed with
   :meth:`observer_may` (the E-stop); an operator needs the control lease
   except on :meth:`lease_free` elements (*Take control*).  A refused change is
   undone in that client's browser and reported to ``on_refused``.

Threading: the handshake and message checks run on viser's event loop; they
do dict look-ups only.
"""

from __future__ import annotations

import sys
import threading
from typing import Any, Callable
from urllib.parse import parse_qsl, urlencode

from ._context import set_principal
from ._lease import LeaseHeld
from ._policy import Principal, Role
from ._security import Security

__all__ = ["ViserGate", "ViserGateError"]

_BUILD_LOCK = threading.Lock()


class ViserGateError(RuntimeError):
    """The gate could not be put in front of viser: the view is not served."""


class ViserGate:
    """Checks on one viser server.

    Args:
        security: the console's settings (shared with the API).
        on_refused: ``fn(client_id, principal_or_None, label, reason)`` when a GUI change is refused (viser's event loop).
    """

    def __init__(self, security: Security, *, on_refused: Callable[[int, Principal | None, str, str], None] | None = None) -> None:
        self.security = security
        self.on_refused = on_refused
        self.server = None
        self._who: dict[int, Principal] = {}
        self._conns: dict[int, Any] = {}
        self._observer_ok: set[str] = set()
        self._lease_free: set[str] = set()
        self._installed = False
        self.refused = 0
        """GUI messages refused so far (all clients)."""

    # -- construction --------------------------------------------------------------
    def build(self, factory: Callable[[], Any]):
        """``factory()`` builds the ``viser.ViserServer``; returns it with the gate installed."""
        import viser
        import websockets.asyncio.server as ws_server_mod

        orig = ws_server_mod.serve
        gate = self

        def serve(handler, host, port, *args, **kw):
            if sys._getframe(1).f_globals.get("__name__") == "viser.infra._infra":
                kw["process_request"] = gate._wrap(kw.get("process_request"))
                ctx = gate.security.ssl_context()
                if ctx is not None:
                    kw["ssl"] = ctx
                gate._installed = True
            return orig(handler, host, port, *args, **kw)

        with _BUILD_LOCK:
            ws_server_mod.serve = serve
            try:
                server = factory()
            finally:
                ws_server_mod.serve = orig
        if not self._installed:
            server.stop()
            raise ViserGateError(f"the viser gate could not be installed (viser {viser.__version__} serves its WebSocket differently): refusing to serve an unprotected view")
        self.server = server
        self.security.add_port(server.get_port())
        ws = server._websock_server
        ws.on_client_connect(self._on_connect)
        ws.on_client_disconnect(self._on_disconnect)
        inner = ws._handle_incoming_message

        async def filtered(client_id, message) -> None:
            if type(message).__name__ in _GUARDED and not self._allowed(client_id, message):
                return
            await inner(client_id, message)

        ws._handle_incoming_message = filtered
        self._wrap_executor(server)
        return server

    def _wrap_executor(self, server) -> None:
        """Each GUI callback runs with its client's principal (no stale one from the pool thread's last task)."""
        pool = server._thread_executor
        submit = pool.submit

        def run_as(who, fn, args, kwargs):
            set_principal(who)
            try:
                return fn(*args, **kwargs)
            finally:
                set_principal(None)

        def gated_submit(fn, *args, **kwargs):
            cid = getattr(args[0], "client_id", None) if args else None
            return submit(run_as, self.principal(cid), fn, args, kwargs)

        pool.submit = gated_submit

    # -- which elements ----------------------------------------------------------------
    def observer_may(self, *handles) -> None:
        """Elements every authenticated client may use (the E-stop)."""
        self._observer_ok.update(h._impl.uuid for h in handles)

    def lease_free(self, *handles) -> None:
        """Elements an operator may use without holding control (*Take control*)."""
        self._lease_free.update(h._impl.uuid for h in handles)

    def principal(self, client_id: int | None) -> Principal | None:
        return None if client_id is None else self._who.get(int(client_id))

    def act(self, client_id: int | None) -> Principal | None:
        """Set the principal of ``client_id`` for this thread (call at the top of a GUI callback)."""
        who = self.principal(client_id)
        set_principal(who)
        return who

    # -- handshake -------------------------------------------------------------------
    def _wrap(self, inner):
        def process_request(connection, request):
            resp = self._process_request(connection, request)
            if resp is not None or inner is None:
                return resp
            return inner(connection, request)

        return process_request

    def _process_request(self, connection, request):
        sec = self.security
        hdrs = {k.lower(): v for k, v in request.headers.raw_items()}
        host = hdrs.get("host")
        if not sec.host_ok(host):
            return connection.respond(403, f"Host {host!r} is not this console's (DNS rebinding guard)\n")
        origin = hdrs.get("origin")
        if origin is not None and not sec.origin_ok(origin):
            return connection.respond(403, f"Origin {origin!r} may not use this console (add it with --allow-origin)\n")
        path, _, qs = request.path.partition("?")
        is_ws = hdrs.get("upgrade", "").lower() == "websocket"
        if qs and "token=" in qs and not is_ws and sec.tokens is not None:
            pairs = parse_qsl(qs, keep_blank_values=True)
            tok = next((v for k, v in pairs if k == "token"), None)
            if sec.tokens.role_of(tok):
                rest = urlencode([(k, v) for k, v in pairs if k != "token"])
                resp = connection.respond(303, "")
                resp.headers["Location"] = path + ("?" + rest if rest else "")
                resp.headers["Set-Cookie"] = sec.set_cookie(tok)
                resp.headers["Cache-Control"] = "no-store"
                return resp
        who = sec.authenticate(hdrs, query_token=None, address=str(connection.remote_address[0]), agent="viser")
        if who is None:
            return connection.respond(401, "mipexo: open the view with the URL `mipexo serve` printed (it carries ?token=...)\n")
        return None

    # -- clients -----------------------------------------------------------------------
    async def _on_connect(self, conn) -> None:
        raw = self.server._websock_server._live_connections.get(conn.client_id)
        who = None
        if raw is not None and raw.request is not None:
            hdrs = {k.lower(): v for k, v in raw.request.headers.raw_items()}
            who = self.security.authenticate(hdrs, query_token=None, address=str(raw.remote_address[0]), agent=f"viser:{conn.client_id}")
        if who is None:  # the handshake let it through: cannot happen, but never serve it
            if raw is not None:
                await raw.close(1008, "authentication required")
            return
        self._who[conn.client_id] = who
        self._conns[conn.client_id] = conn

    async def _on_disconnect(self, conn) -> None:
        who = self._who.pop(conn.client_id, None)
        self._conns.pop(conn.client_id, None)
        holder = self.security.lease.holder
        if who is not None and holder is not None and holder.client == who.client and holder.agent == who.agent:
            # the holder's tab went away: control is free again unless another tab of that client is open
            if not any(w.client == who.client for w in self._who.values()):
                self.security.lease.release(client=who.client)

    # -- messages --------------------------------------------------------------------
    def _allowed(self, client_id: int, message) -> bool:
        who = self._who.get(client_id)
        uuid = getattr(message, "uuid", None)
        handle = self.server.gui._gui_input_handle_from_uuid.get(uuid) if uuid is not None else None
        label = getattr(handle, "label", None) or type(message).__name__
        reason = None
        if who is None:
            reason = "not authenticated"
        elif uuid in self._observer_ok:
            return True
        elif who.role < Role.OPERATOR:
            reason = f"an observer may not use '{label}' (view, recordings and the E-stop only)"
        elif uuid in self._lease_free:
            return True
        else:
            try:
                set_principal(who)
                self.security.lease.check(who)
                return True
            except LeaseHeld as exc:
                reason = str(exc)
        self.refused += 1
        self._undo(client_id, message, handle)
        if self.on_refused is not None:
            try:
                self.on_refused(client_id, who, label, reason)
            except Exception:
                pass
        return False

    def _undo(self, client_id: int, message, handle) -> None:
        """Put the refused element back to the server's value in that client's browser."""
        conn = self._conns.get(client_id)
        if conn is None or handle is None or type(message).__name__ != "GuiUpdateMessage":
            return
        from viser._messages import GuiUpdateMessage

        state = handle._impl
        back = {k: getattr(state, k) for k in message.updates if hasattr(state, k)}
        if back:
            conn.queue_message(GuiUpdateMessage(state.uuid, back))


_GUARDED = frozenset(
    {
        "GuiUpdateMessage",
        "GuiButtonHoldMessage",
        "GuiFormSubmitMessage",
        "GuiFormDirtyMessage",
        "FileTransferStartUpload",
        "FileTransferPart",
        "CommandTriggerMessage",
    }
)
"""Client messages that change something; the rest (camera, pointer, ack) pass."""

"""ASGI middleware: Host, Origin, token, role, simple-request and lease checks on every door.

Order of the checks, for every HTTP request and WebSocket handshake:

1. ``Host`` must be one of the console's own (DNS rebinding guard) -> 403.
2. ``Origin``, when present, must be the console's own or ``--allow-origin`` -> 403.
3. ``GET ...?token=T`` with a valid token: 303 to the same URL without it, with
   an HttpOnly, SameSite=Strict cookie (the token leaves the address bar).
4. The principal: ``Authorization: Bearer``, the cookie, or (WebSocket only) ``?token=``.
5. What the door needs (:data:`~console.security._policy.ROUTE_RULES`): none -> 401,
   too low a role -> 403.
6. A state change: a "simple" content type (text/plain, form data) -> 415; a
   cookie-authenticated write without ``Origin`` -> 403 (a browser always sends
   ``Origin`` with POST/PUT/DELETE, so only a forged or legacy request lacks it).
7. Lease doors: another client holds control -> 409.

The principal is then set in :func:`~console.security.current_principal` for the
endpoint (and the events it causes).  Pure ASGI, a few dict look-ups per request.
"""

from __future__ import annotations

import json
from urllib.parse import parse_qsl, urlencode

from ._context import set_principal, _PRINCIPAL
from ._lease import LeaseHeld
from ._policy import STATE_CHANGING, Need, Role, need_for
from ._security import Security

__all__ = ["SecurityMiddleware", "SIMPLE_CONTENT_TYPES"]

SIMPLE_CONTENT_TYPES = frozenset({"text/plain", "application/x-www-form-urlencoded", "multipart/form-data"})
"""Content types a cross-origin page may send without a CORS preflight."""


class SecurityMiddleware:
    """Wraps the console's ASGI app; see the module docstring for the checks."""

    def __init__(self, app, *, security: Security) -> None:
        self.app = app
        self.security = security

    async def __call__(self, scope, receive, send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        sec = self.security
        headers: dict[str, str] = {}
        for k, v in scope["headers"]:
            headers[k.decode("latin-1").lower()] = v.decode("latin-1")
        path = scope["path"]
        method = "WS" if kind == "websocket" else scope["method"]
        host = headers.get("host")
        if not sec.host_ok(host):
            return await _refuse(scope, receive, send, 403, f"Host {host!r} is not this console's (DNS rebinding guard); use one of {sorted(sec.allowed_hosts())} or --allow-origin")
        origin = headers.get("origin")
        if origin is not None and not sec.origin_ok(origin):
            return await _refuse(scope, receive, send, 403, f"Origin {origin!r} may not use this console (add it with --allow-origin)")
        qs = scope.get("query_string", b"")
        query_token = None
        if b"token=" in qs:
            pairs = parse_qsl(qs.decode("latin-1"), keep_blank_values=True)
            query_token = next((v for k, v in pairs if k == "token"), None)
            if method == "GET" and sec.tokens is not None and sec.tokens.role_of(query_token):
                rest = urlencode([(k, v) for k, v in pairs if k != "token"])
                return await _redirect(send, path + ("?" + rest if rest else ""), sec.set_cookie(query_token))
        client = scope.get("client") or ("?", 0)
        address = f"{client[0]}"
        who = sec.authenticate(headers, query_token=query_token if kind == "websocket" else None, address=address, agent="api")
        need = need_for(method, path)
        if need is not Need.PUBLIC:
            if who is None:
                return await _refuse(scope, receive, send, 401, "authentication required: send Authorization: Bearer TOKEN (the token `mipexo serve` printed, or the auth file's)", bearer=True)
            if need in (Need.OPERATOR, Need.CONTROL) and who.role < Role.OPERATOR:
                return await _refuse(scope, receive, send, 403, f"{method} {path} needs the operator role (this token is an {who.role.name.lower()}'s: view, telemetry, recordings and the E-stop)")
        if method in STATE_CHANGING:
            ctype = headers.get("content-type", "").split(";", 1)[0].strip().lower()
            if ctype in SIMPLE_CONTENT_TYPES:
                return await _refuse(scope, receive, send, 415, f"state changes need Content-Type: application/json (or no body), not {ctype}")
            if who is not None and who.via == "cookie" and origin is None:
                return await _refuse(scope, receive, send, 403, "a cookie-authenticated state change needs an Origin header (send Authorization: Bearer instead)")
        tok = set_principal(who)
        try:
            if need is Need.CONTROL:
                try:
                    sec.lease.check(who)
                except LeaseHeld as exc:
                    return await _refuse(scope, receive, send, 409, str(exc))
            await self.app(scope, receive, send)
        finally:
            _PRINCIPAL.reset(tok)


async def _redirect(send, location: str, cookie: str) -> None:
    await send(
        {
            "type": "http.response.start",
            "status": 303,
            "headers": [(b"location", location.encode("latin-1")), (b"set-cookie", cookie.encode("latin-1")), (b"content-length", b"0"), (b"cache-control", b"no-store")],
        }
    )
    await send({"type": "http.response.body", "body": b""})


async def _refuse(scope, receive, send, status: int, detail: str, *, bearer: bool = False) -> None:
    if scope["type"] == "websocket":
        # before accept: uvicorn answers the handshake with 403
        await receive()  # websocket.connect
        await send({"type": "websocket.close", "code": 1008, "reason": detail[:120]})
        return
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if bearer:
        headers.append((b"www-authenticate", b'Bearer realm="mipexo"'))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})

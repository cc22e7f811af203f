"""The console's security settings: tokens, the Host/Origin allowlists, the control lease.

One :class:`Security` per console, shared by the API (middleware) and the view
(viser gate).  :meth:`Security.create` applies the start-up rules and raises
:class:`SecurityError` (a one-line message naming the flag to change):

* authentication is on by default, also on loopback; ``no_auth`` only on loopback;
* binding beyond loopback needs TLS (``tls_cert`` + ``tls_key``) or ``insecure``.
"""

from __future__ import annotations

import ipaddress
import socket
import ssl
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping
from urllib.parse import urlsplit

from ._lease import ControlLease
from ._policy import Principal, Role
from ._tokens import AuthFileError, TokenStore, load_auth_file

__all__ = ["Security", "SecurityError", "is_loopback"]

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


class SecurityError(ValueError):
    """A start-up setting that is refused; the message is one line."""


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _norm_origin(origin: str) -> str:
    u = urlsplit(origin.strip())
    if u.scheme not in ("http", "https") or not u.hostname or u.path not in ("", "/") or u.query or u.username:
        raise SecurityError(f"--allow-origin {origin!r}: expected scheme://host[:port], e.g. https://console.lab:8080")
    port = u.port or (443 if u.scheme == "https" else 80)
    host = f"[{u.hostname}]" if ":" in u.hostname else u.hostname
    return f"{u.scheme}://{host.lower()}:{port}"


@dataclass
class Security:
    """Tokens, allowlists and the control lease of one console.

    Build it with :meth:`create`.  ``tokens`` None means ``--no-auth``: every
    client is an operator (loopback only).
    """

    tokens: TokenStore | None
    host: str = "127.0.0.1"
    ports: set[int] = field(default_factory=set)
    extra_origins: tuple[str, ...] = ()
    tls_cert: str | None = None
    tls_key: str | None = None
    lease: ControlLease = field(default_factory=ControlLease)

    @classmethod
    def create(
        cls,
        *,
        host: str = "127.0.0.1",
        ports: tuple[int, ...] = (),
        auth_file: str | None = None,
        no_auth: bool = False,
        insecure: bool = False,
        tls_cert: str | None = None,
        tls_key: str | None = None,
        allow_origins: tuple[str, ...] = (),
    ) -> "Security":
        """Apply the start-up rules; SecurityError (one line) when a setting is refused."""
        loop = is_loopback(host)
        if no_auth and not loop:
            raise SecurityError(f"--no-auth is allowed only on loopback (127.0.0.1), not with --host {host}")
        if no_auth and auth_file:
            raise SecurityError("--no-auth and --auth-file exclude each other")
        if bool(tls_cert) != bool(tls_key):
            raise SecurityError("--tls-cert and --tls-key go together (give both)")
        if tls_cert:
            for flag, p in (("--tls-cert", tls_cert), ("--tls-key", tls_key)):
                if not Path(p).is_file():
                    raise SecurityError(f"{flag} {p}: no such file")
            try:
                ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(tls_cert, tls_key)
            except (ssl.SSLError, OSError) as exc:
                raise SecurityError(f"--tls-cert/--tls-key: cannot load the certificate and key ({exc})") from None
        if not loop and not tls_cert and not insecure:
            raise SecurityError(
                f"--host {host} reaches beyond this machine: give --tls-cert and --tls-key, or --insecure to serve plain HTTP on the lab network"
            )
        try:
            tokens = None if no_auth else (load_auth_file(auth_file) if auth_file else TokenStore.generate())
        except AuthFileError as exc:
            raise SecurityError(str(exc)) from None
        extra = tuple(_norm_origin(o) for o in allow_origins)
        return cls(tokens=tokens, host=host, ports=set(ports), extra_origins=extra, tls_cert=tls_cert, tls_key=tls_key)

    # -- allowlists ------------------------------------------------------------
    @property
    def scheme(self) -> str:
        return "https" if self.tls_cert else "http"

    def _names(self) -> set[str]:
        h = self.host.lower()
        h = f"[{h}]" if ":" in h and not h.startswith("[") else h
        names = {h}
        if is_loopback(self.host):
            names.update(LOOPBACK_NAMES)
        elif h in ("0.0.0.0", "[::]"):
            names.update(LOOPBACK_NAMES)
            for n in {socket.gethostname(), socket.getfqdn()}:
                names.add(n.lower())
        return names

    def _extra(self) -> list[tuple[str, str, str]]:
        """(scheme, host, port) of each ``--allow-origin``."""
        out = []
        for o in self.extra_origins:
            scheme, rest = o.split("://", 1)
            host, port = rest.rsplit(":", 1)
            out.append((scheme, host, port))
        return out

    def allowed_hosts(self) -> set[str]:
        """``Host`` header values accepted: the bound names with each console port, and the extra origins' hosts."""
        out = {f"{n}:{p}" for n in self._names() for p in self.ports}
        for scheme, host, port in self._extra():
            out.add(f"{host}:{port}")
            if (scheme, port) in (("http", "80"), ("https", "443")):
                out.add(host)
        return out

    def allowed_origins(self) -> set[str]:
        """``Origin`` header values accepted: the console's own pages and the ``--allow-origin`` ones."""
        out = {f"{self.scheme}://{n}:{p}" for n in self._names() for p in self.ports}
        for scheme, host, port in self._extra():
            out.add(f"{scheme}://{host}:{port}")
            if (scheme, port) in (("http", "80"), ("https", "443")):
                out.add(f"{scheme}://{host}")
        return out

    def add_port(self, port: int) -> None:
        self.ports.add(int(port))
        self._cache = None

    _cache: tuple | None = None

    def _sets(self) -> tuple[set[str], set[str]]:
        if self._cache is None:
            self._cache = (self.allowed_hosts(), self.allowed_origins())
        return self._cache

    def host_ok(self, host: str | None) -> bool:
        return host is not None and host.lower() in self._sets()[0]

    def origin_ok(self, origin: str) -> bool:
        return origin.lower() in self._sets()[1]

    # -- authentication --------------------------------------------------------
    @property
    def auth(self) -> bool:
        return self.tokens is not None

    @property
    def cookie_name(self) -> str:
        return self.tokens.cookie_name if self.tokens else "mipexo-noauth"

    def authenticate(self, headers: Mapping[str, str], *, query_token: str | None, address: str, agent: str) -> Principal | None:
        """The principal of a request: ``Authorization: Bearer``, then the cookie, then ``?token=``."""
        name = headers.get("x-mipexo-client")
        client = f"{name[:40]}@{address}" if name else address
        if self.tokens is None:
            return Principal(Role.OPERATOR, address, client, via="none", agent=agent)
        auth = headers.get("authorization")
        if auth:
            scheme, _, tok = auth.partition(" ")
            role = self.tokens.role_of(tok.strip()) if scheme.lower() == "bearer" else None
            return Principal(role, address, client, via="bearer", agent=agent) if role else None
        cookie = headers.get("cookie")
        if cookie:
            name = self.cookie_name + "="
            for part in cookie.split(";"):
                part = part.strip()
                if part.startswith(name):
                    role = self.tokens.role_of(part[len(name) :])
                    if role:
                        return Principal(role, address, client, via="cookie", agent=agent)
        if query_token:
            role = self.tokens.role_of(query_token)
            if role:
                return Principal(role, address, client, via="query", agent=agent)
        return None

    def set_cookie(self, token: str) -> str:
        """The ``Set-Cookie`` value that trades ``?token=`` for a cookie (HttpOnly, SameSite=Strict)."""
        secure = "; Secure" if self.tls_cert else ""
        return f"{self.cookie_name}={token}; Path=/; HttpOnly; SameSite=Strict{secure}"

    def url(self, base: str, role: Role = Role.OPERATOR) -> str:
        """``base`` with ``?token=`` for ``role`` (the URL ``serve`` prints once)."""
        if self.tokens is None:
            return base
        tok = self.tokens.operator if role is Role.OPERATOR else self.tokens.observer
        if tok is None:
            return base
        return f"{base}{'&' if '?' in base else '?'}token={tok}"

    def bearer(self, role: Role = Role.OPERATOR) -> dict[str, str]:
        """Request headers for an API client with ``role``'s token (tests, benches)."""
        if self.tokens is None:
            return {}
        tok = self.tokens.operator if role is Role.OPERATOR else self.tokens.observer
        return {"Authorization": f"Bearer {tok}"}

    def ssl_context(self) -> ssl.SSLContext | None:
        if not self.tls_cert:
            return None
        ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        ctx.load_cert_chain(self.tls_cert, self.tls_key)
        return ctx

    # -- events ----------------------------------------------------------------
    def bind_events(self, emit: Callable[[str, str, dict], None]) -> None:
        """``emit(kind, text, data)`` for control changes (the runtime's event log)."""
        self.lease.on_change = lambda text, data: emit("control", text, data)

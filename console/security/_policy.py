"""Who may do what: roles, the principal of a request, and the table of (method, path) -> role.

The table is the one place that says which door needs which key.  A request
that matches no rule is refused by default for anything that changes state
(``CONTROL``) and needs at least an observer to read (fail closed).
"""

from __future__ import annotations

import enum
import fnmatch
from dataclasses import dataclass

__all__ = ["Role", "Need", "Principal", "Rule", "ROUTE_RULES", "need_for", "STATE_CHANGING"]


class Role(enum.IntEnum):
    """A token's role; a higher role may do everything a lower one may."""

    OBSERVER = 1
    """View, telemetry, recordings, and the E-stop (every person present may stop the leg)."""
    OPERATOR = 2
    """Everything: trials, gains, reset; state changes also need the control lease."""


class Need(enum.Enum):
    """What a door asks of a request."""

    PUBLIC = "public"
    """No token (the API docs page, the OpenAPI schema, the docs' assets)."""
    OBSERVER = "observer"
    """An observer or operator token (read state, telemetry, recordings, the E-stop)."""
    OPERATOR = "operator"
    """An operator token, no lease (taking or releasing control)."""
    CONTROL = "control"
    """An operator token and the control lease (every other state change)."""


STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})


@dataclass(frozen=True)
class Principal:
    """Who acts: the role of the token presented, the client address, and a client name.

    ``client`` is the key of the control lease: the client address, so the
    browser tabs and scripts of one workstation are one operator, or
    ``<name>@<address>`` when an API caller names itself with ``X-Mipexo-Client``.
    ``agent`` says through what it acts ("api", "viser:3").
    """

    role: Role
    address: str
    client: str
    via: str = "bearer"
    """How the token came: "bearer", "cookie", "query", "none" (``--no-auth``)."""
    agent: str = "api"

    @property
    def label(self) -> str:
        return f"{self.role.name.lower()} {self.client} ({self.agent})"

    def to_dict(self) -> dict:
        return {"role": self.role.name.lower(), "address": self.address, "client": self.client, "agent": self.agent}


@dataclass(frozen=True)
class Rule:
    """``method`` ("*" for any, "WS" for a WebSocket) and a glob ``path`` -> what is needed."""

    method: str
    path: str
    need: Need


ROUTE_RULES: tuple[Rule, ...] = (
    Rule("GET", "/", Need.PUBLIC),
    Rule("GET", "/docs", Need.PUBLIC),
    Rule("GET", "/docs/oauth2-redirect", Need.PUBLIC),
    Rule("GET", "/redoc", Need.PUBLIC),
    Rule("GET", "/openapi.json", Need.PUBLIC),
    Rule("GET", "/static/docs/*", Need.PUBLIC),
    Rule("WS", "/api/telemetry", Need.OBSERVER),
    Rule("POST", "/api/estop", Need.OBSERVER),
    Rule("POST", "/api/control/take", Need.OPERATOR),
    Rule("POST", "/api/control/release", Need.OPERATOR),
    Rule("GET", "/api/*", Need.OBSERVER),
    Rule("*", "/api/*", Need.CONTROL),
)
"""First match wins.  Read top to bottom: the docs are public, the E-stop needs
any token, taking control needs an operator, every other write needs the lease."""


def need_for(method: str, path: str, rules: tuple[Rule, ...] = ROUTE_RULES) -> Need:
    """What ``method path`` needs (``method`` "WS" for a WebSocket); fail closed when no rule matches."""
    method = method.upper()
    if method == "HEAD":  # a HEAD is a GET without the body
        method = "GET"
    for r in rules:
        if (r.method == "*" and method != "WS" or r.method == method) and fnmatch.fnmatchcase(path, r.path):
            return r.need
    return Need.OBSERVER if method in ("GET", "OPTIONS") else Need.CONTROL

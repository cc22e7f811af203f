"""Who may move the leg: tokens, roles, Host/Origin checks, the control lease, the viser gate.

One :class:`Security` per console (``Security.create(...)`` applies the start-up
rules), shared by the API (:func:`install`: the middleware and ``/api/control``)
and the view (:class:`ViserGate`).  The table of which door needs which role is
:data:`ROUTE_RULES`.  See docs/SECURITY.md.
"""

from ._context import acting_as, current_principal
from ._lease import ControlLease, LeaseHeld
from ._middleware import SIMPLE_CONTENT_TYPES, SecurityMiddleware
from ._policy import ROUTE_RULES, Need, Principal, Role, Rule, need_for
from ._security import Security, SecurityError, is_loopback
from ._tokens import AuthFileError, TokenStore, load_auth_file
from ._viser_gate import ViserGate, ViserGateError

__all__ = [
    "AuthFileError",
    "ControlLease",
    "LeaseHeld",
    "Need",
    "Principal",
    "ROUTE_RULES",
    "Role",
    "Rule",
    "SIMPLE_CONTENT_TYPES",
    "Security",
    "SecurityError",
    "SecurityMiddleware",
    "TokenStore",
    "ViserGate",
    "ViserGateError",
    "acting_as",
    "current_principal",
    "install",
    "is_loopback",
    "load_auth_file",
    "need_for",
]


def install(app, security: Security) -> None:
    """Put ``security`` in front of the FastAPI ``app``: the middleware, ``/api/control``, CORS if configured."""
    from ._routes import control_router

    app.state.security = security
    app.include_router(control_router, prefix="/api")
    app.add_middleware(SecurityMiddleware, security=security)
    if security.extra_origins:
        from starlette.middleware.cors import CORSMiddleware

        origins = sorted({o for o in security.allowed_origins() if any(o.startswith(e.rsplit(":", 1)[0]) for e in security.extra_origins)})
        app.add_middleware(
            CORSMiddleware,
            allow_origins=origins,
            allow_credentials=True,
            allow_methods=["GET", "POST", "PUT"],
            allow_headers=["Authorization", "Content-Type", "X-Mipexo-Client"],
        )

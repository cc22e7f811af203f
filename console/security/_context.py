"""The principal of the request or GUI callback being served (a context variable).

The middleware and the viser gate set it; :class:`console.live.events.EventLog` reads
it when it records an event, so every state change carries who made it without
each call passing it along.  FastAPI copies the context into the thread pool
that runs plain ``def`` endpoints.
"""

from __future__ import annotations

import contextlib
import contextvars
from typing import Iterator

from ._policy import Principal

__all__ = ["current_principal", "acting_as", "set_principal"]

_PRINCIPAL: contextvars.ContextVar[Principal | None] = contextvars.ContextVar("mipexo_principal", default=None)


def current_principal() -> Principal | None:
    """Who is acting in this thread / task, or None (the console itself, a test)."""
    return _PRINCIPAL.get()


def set_principal(who: Principal | None) -> contextvars.Token:
    return _PRINCIPAL.set(who)


@contextlib.contextmanager
def acting_as(who: Principal | None) -> Iterator[None]:
    """``with acting_as(p): rt.start_trial(...)`` records ``p`` on the events it causes."""
    tok = _PRINCIPAL.set(who)
    try:
        yield
    finally:
        _PRINCIPAL.reset(tok)

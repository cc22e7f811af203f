"""The control lease: one operator client at a time may change the leg's state.

The first operator action of a client takes a free lease; a lease held by
another client is taken only explicitly (``POST /api/control/take``, the
view's *Take control* button), and every change of holder is an event (shown to
every client, written into the event log and the recording).  The E-stop needs
no lease.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

from ._policy import Principal, Role

__all__ = ["ControlLease", "LeaseHeld"]


class LeaseHeld(RuntimeError):
    """Another client holds control; the message names it and how to take over."""


class ControlLease:
    """Who holds control, since when.

    Args:
        on_change: ``fn(text, data)`` after every change of holder (called in the caller's thread).
    """

    def __init__(self, *, on_change: Callable[[str, dict], None] | None = None) -> None:
        self._lock = threading.Lock()
        self.holder: Principal | None = None
        self.since: float | None = None
        self.on_change = on_change

    def status(self) -> dict:
        h = self.holder
        return {"holder": None if h is None else h.to_dict(), "since": self.since}

    def check(self, who: Principal) -> None:
        """Take a free lease or keep one's own; LeaseHeld if another client holds it."""
        if who.role < Role.OPERATOR:
            raise LeaseHeld(f"{who.role.name.lower()} tokens cannot hold control")
        with self._lock:
            h = self.holder
            if h is not None and h.client == who.client:
                if h.agent != who.agent:
                    self.holder = who
                return
            if h is not None:
                raise LeaseHeld(
                    f"control is held by {h.label} since {time.strftime('%H:%M:%S', time.localtime(self.since))}; "
                    "take it over explicitly (POST /api/control/take, or the view's 'Take control' button)"
                )
            self.holder, self.since = who, time.time()
        self._changed(f"control taken by {who.label}", who, None)

    def take(self, who: Principal) -> dict:
        """Take control, also from another holder (explicit take-over)."""
        if who.role < Role.OPERATOR:
            raise LeaseHeld(f"{who.role.name.lower()} tokens cannot hold control")
        with self._lock:
            prev = self.holder
            if prev is not None and prev.client == who.client:
                return self.status()
            self.holder, self.since = who, time.time()
        text = f"control taken over by {who.label} from {prev.label}" if prev else f"control taken by {who.label}"
        self._changed(text, who, prev)
        return self.status()

    def release(self, who: Principal | None = None, *, client: str | None = None) -> bool:
        """Give control back (by its holder, or when client ``client`` goes away)."""
        name = client if client is not None else (who.client if who else None)
        with self._lock:
            h = self.holder
            if h is None or h.client != name:
                return False
            self.holder, self.since = None, None
        self._changed(f"control released by {h.label}" if client is None else f"control released: {h.label} disconnected", h, None)
        return True

    def _changed(self, text: str, who: Principal, prev: Principal | None) -> None:
        fn = self.on_change
        if fn is not None:
            fn(text, {"holder": self.status()["holder"], "previous": None if prev is None else prev.to_dict(), "by": who.to_dict()})

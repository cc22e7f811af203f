"""The event log: what an operator should see and the recording should keep.

Every gain or simulation-parameter change, mark, trial and fault is an
:class:`Event`; :class:`EventLog` keeps the newest 500 and hands each one to the
open recorder and to every subscriber (WebSocket clients, the viser view).
"""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass, field
from typing import Callable

from console.security import current_principal

__all__ = ["Conflict", "EngineUnavailable", "Event", "EventLog"]


class Conflict(RuntimeError):
    """The request does not fit the current state (a trial is running, a fault is latched)."""


class EngineUnavailable(Conflict):
    """The request needs the engine process, which is gone (``engine_lost``): HTTP 503, never a silent 200."""


@dataclass(frozen=True)
class Event:
    """Something an operator should see and the recording should keep."""

    time: float
    """Wall clock (s since the epoch)."""
    kind: str
    """"gain", "sim", "mark", "fault" (``data["fault"]`` = "engine_lost" for a lost engine), "trial",
    "controller", "record", "recording_failed" (the file cannot be written; control goes on), "engine" (restarted), "catalog"."""
    source: str
    text: str
    data: dict = field(default_factory=dict)
    who: dict | None = None
    """Who caused it: ``{"role", "address", "client", "agent"}`` (console.security), None for the console itself."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)



class EventLog:
    """The newest events, their subscribers, and the recorder they are written to.

    Subclasses (the :class:`~console.live.runtime.Runtime`) set ``_recorder``.
    """

    _recorder = None

    def _init_events(self) -> None:
        self.events: collections.deque[Event] = collections.deque(maxlen=500)
        self._subscribers: list[Callable[[Event], None]] = []

    def subscribe(self, fn: Callable[[Event], None]) -> None:
        """``fn(event)`` for every event, called in the thread that caused it; must not block."""
        self._subscribers.append(fn)

    def unsubscribe(self, fn: Callable[[Event], None]) -> None:
        try:
            self._subscribers.remove(fn)
        except ValueError:
            pass

    def notify(self, kind: str, source: str, text: str, **data) -> Event:
        """An event from another part of the console (e.g. ``catalog``) to the subscribers and the recording."""
        import time

        ev = Event(time.time(), kind, source, text, data)
        self._emit(ev)
        return ev

    def _emit(self, ev: Event) -> None:
        who = current_principal() if ev.who is None else None
        if who is not None:  # who acts in this request / GUI callback (console.security)
            ev = dataclasses.replace(ev, who=who.to_dict())
        self.events.append(ev)
        rec = self._recorder
        by = f" [{who.label}]" if who is not None else ""
        if rec is not None and (ev.kind not in ("gain", "sim") or by):  # gain values are logged by log_gain_changes; who changed them here
            rec.log_text(f"[{ev.kind}] {ev.source}{by}: {ev.text}", level="WARN" if ev.kind == "fault" else "INFO")
        for fn in list(self._subscribers):
            try:
                fn(ev)
            except Exception:
                pass

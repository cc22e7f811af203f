"""Commands into the engine process: request/reply messages (plain dicts) over a ``multiprocessing`` pipe pair.

:class:`CommandClient` (console side) and :class:`CommandServer` (a small thread
of the engine process, handing work to the control thread), plus fire-and-forget
heartbeats.  The control thread itself never blocks on the pipe.
"""

from __future__ import annotations

import itertools
import threading
import time
from multiprocessing.connection import Connection
from typing import Any, Callable

__all__ = ["CommandClient", "CommandServer", "CommandError"]


class CommandError(RuntimeError):
    """The engine refused a command (the reply's ``error``), or did not answer."""


class CommandClient:
    """Console side of the command channel.  Thread-safe.

    Args:
        tx: connection the engine receives on.
        rx: connection the engine replies on.
    """

    def __init__(self, tx: Connection, rx: Connection) -> None:
        self._tx, self._rx = tx, rx
        self._send_lock = threading.Lock()
        self._call_lock = threading.Lock()
        self._ids = itertools.count(1)
        self.closed = False

    def send(self, kind: str, **payload: Any) -> None:
        """Fire and forget (heartbeats).  Raises CommandError if the engine is gone."""
        msg = {"id": 0, "kind": kind, **payload}
        try:
            with self._send_lock:
                self._tx.send(msg)
        except (OSError, EOFError, ValueError) as exc:
            raise CommandError(f"engine channel closed ({exc})") from exc

    def call(self, kind: str, *, timeout: float = 5.0, **payload: Any) -> dict:
        """Send a request and wait for its reply; raise CommandError on refusal or timeout."""
        with self._call_lock:
            mid = next(self._ids)
            try:
                with self._send_lock:
                    self._tx.send({"id": mid, "kind": kind, **payload})
                deadline = time.monotonic() + timeout
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0 or not self._rx.poll(left):
                        raise CommandError(f"engine did not answer {kind!r} within {timeout:g} s")
                    reply = self._rx.recv()
                    if reply.get("id") == mid:
                        break  # older replies (timed-out calls) are dropped
            except (OSError, EOFError, ValueError) as exc:
                raise CommandError(f"engine channel closed ({exc})") from exc
        if not reply.get("ok", False):
            raise CommandError(reply.get("error") or f"{kind} refused")
        return reply

    def close(self) -> None:
        self.closed = True
        for c in (self._tx, self._rx):
            try:
                c.close()
            except OSError:
                pass


class CommandServer:
    """Engine side of the command channel: a receiving thread and a worker thread.

    The receiving thread reads the pipe and handles heartbeats itself; requests
    go to the worker thread, one at a time, in order.  A slow request (building
    a trial: ~0.5-1 s for the two-link leg) therefore never delays a heartbeat
    past the watchdog's timeout.

    Args:
        rx: connection commands arrive on.
        tx: connection replies go out on (written by the worker thread only).
        handler: ``msg -> dict`` (extra reply fields); raise any exception to refuse.
        on_heartbeat: called for each heartbeat message.
        on_closed: called once when the console side is gone (EOF).
    """

    def __init__(
        self,
        rx: Connection,
        tx: Connection,
        handler: Callable[[dict], dict | None],
        *,
        on_heartbeat: Callable[[], None],
        on_closed: Callable[[str], None],
    ) -> None:
        import queue

        self._rx, self._tx = rx, tx
        self._handler = handler
        self._on_heartbeat = on_heartbeat
        self._on_closed = on_closed
        self._requests: "queue.SimpleQueue[dict | None]" = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._serve, name="engine-commands", daemon=True)
        self.worker = threading.Thread(target=self._work, name="engine-command-worker", daemon=True)

    def start(self) -> None:
        self.worker.start()
        self.thread.start()

    def _serve(self) -> None:
        while True:
            try:
                msg = self._rx.recv()
            except (EOFError, OSError):
                self._on_closed("console pipe closed")
                self._requests.put(None)
                return
            if msg.get("kind") == "heartbeat":
                self._on_heartbeat()
                continue
            self._requests.put(msg)

    def _work(self) -> None:
        while True:
            msg = self._requests.get()
            if msg is None:
                return
            try:
                extra = self._handler(msg) or {}
                reply = {"id": msg.get("id"), "ok": True, **extra}
            except Exception as exc:  # refuse, with the reason
                reply = {"id": msg.get("id"), "ok": False, "error": str(exc) or type(exc).__name__}
            try:
                self._tx.send(reply)
            except (OSError, ValueError, BrokenPipeError):
                self._on_closed("console pipe closed")
                return

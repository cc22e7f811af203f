"""One served console for browser tests: runtime, shared security, gated view, API thread (the way `mipexo serve` wires them)."""

from __future__ import annotations

import contextlib
import os
import socket
from typing import Iterator

import pytest

CHROMIUM = os.environ.get("MIPEXO_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def require_chromium() -> None:
    """Skip without Debian's Chromium; in CI a missing browser fails instead."""
    if not os.path.exists(CHROMIUM):
        msg = f"no Chromium at {CHROMIUM} (Debian: apt-get install chromium; .ci/run installs it)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


@contextlib.contextmanager
def served_console(recordings) -> Iterator[tuple]:
    """``(runtime, security, view, api)``: tokens on, view and API sharing one Security."""
    from console.live.runtime import Runtime
    from console.security import Security
    from console.web.api import ApiServerThread, create_app
    from console.web.view import ConsoleView

    sec = Security.create()
    rt = Runtime(recordings=recordings).start()
    view = api = None
    try:
        view = ConsoleView(rt, port=free_port(), security=sec).start()
        api = ApiServerThread(create_app(rt, security=sec), port=free_port()).start()
        yield rt, sec, view, api
    finally:
        if api is not None:
            api.stop()
        if view is not None:
            view.close()
        rt.close()

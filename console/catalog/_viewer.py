"""One Rerun web viewer per console, serving a trial's recording (what ``mipexo replay --web`` runs).

The viewer is the ``rerun`` command in its own process group
(:func:`console.commands.replay.viewer_command`), bound to 127.0.0.1 on two free
ports; opening another trial stops the previous viewer first.
"""

from __future__ import annotations

import os
import socket
import subprocess
import threading
import time
from pathlib import Path

__all__ = ["WebViewer"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


class WebViewer:
    """Starts and stops the Rerun web viewer for one file at a time (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.proc: subprocess.Popen | None = None
        self.file: Path | None = None
        self.url: str | None = None

    def open(self, path: str | os.PathLike, *, timeout: float = 20.0) -> str:
        """Serve ``path`` (salvaged first if it ends mid-frame); returns the viewer's URL once it listens.

        Raises:
            RuntimeError: the ``rerun`` command is missing or did not start listening within ``timeout``.
        """
        from ..recording.recorder import salvage_rrd
        from ..commands.replay import viewer_command

        readable, _ = salvage_rrd(path)
        with self._lock:
            self._stop_locked()
            web, grpc = _free_port(), _free_port()
            cmd = viewer_command(str(readable), web=True, bind="127.0.0.1", web_port=web, grpc_port=grpc)
            env = dict(os.environ, BROWSER="true")  # the viewer must not open a browser of its own
            try:
                self.proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            except FileNotFoundError as exc:
                raise RuntimeError("the `rerun` command is missing (pip install rerun-sdk)") from exc
            deadline = time.monotonic() + timeout
            while not (_listening(web) and _listening(grpc)):
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self._stop_locked()
                    raise RuntimeError(f"the Rerun web viewer did not start on 127.0.0.1:{web}")
                time.sleep(0.1)
            self.file = Path(path)
            self.url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy"
            return self.url

    def stop(self) -> None:
        with self._lock:
            self._stop_locked()

    def _stop_locked(self) -> None:
        from ..commands.replay import _stop_group

        if self.proc is not None:
            _stop_group(self.proc)
        self.proc, self.file, self.url = None, None, None

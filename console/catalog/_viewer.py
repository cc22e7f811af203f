"""One Rerun web viewer per console, serving a trial's recording (what ``mipexo replay --web`` runs).

The viewer is Rerun's viewer binary in its own process group
(:func:`console.commands.replay.viewer_command`), bound to 127.0.0.1 on two free
ports; opening another trial stops the previous viewer first.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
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
            self.proc = self._spawn(cmd, env)
            deadline = time.monotonic() + timeout
            while not (_listening(web) and _listening(grpc)):
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self._stop_locked()
                    raise RuntimeError(f"the Rerun web viewer did not start on 127.0.0.1:{web}")
                time.sleep(0.1)
            self.file = Path(path)
            self.url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy"
            return self.url

    @staticmethod
    def _spawn(cmd: list[str], env: dict) -> subprocess.Popen:
        """Start the viewer from a thread that lives as long as it does: the kernel kills the viewer
        (PR_SET_PDEATHSIG, as ``mipexo replay`` does) when that thread's process dies -- a killed
        console leaves no viewer spinning a core -- and not when a short-lived request thread ends."""
        from ..commands.replay import _die_with_parent

        box: dict = {}
        ready = threading.Event()

        def run() -> None:
            try:
                box["proc"] = subprocess.Popen(
                    cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                    preexec_fn=_die_with_parent if sys.platform == "linux" else None,
                )
            except OSError as exc:
                box["error"] = exc
            ready.set()
            if "proc" in box:
                box["proc"].wait()

        threading.Thread(target=run, name="mipexo-rerun-viewer", daemon=True).start()
        ready.wait(10.0)
        if "proc" not in box:
            raise RuntimeError(f"the Rerun viewer could not be started: {box.get('error', 'timeout')} (pip install rerun-sdk)")
        return box["proc"]

    def stop(self) -> None:
        with self._lock:
            self._stop_locked()

    def _stop_locked(self) -> None:
        from ..commands.replay import _stop_group

        if self.proc is not None:
            _stop_group(self.proc)
        self.proc, self.file, self.url = None, None, None

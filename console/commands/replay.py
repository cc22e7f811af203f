"""``mipexo replay FILE.rrd``: open a trial recording in the Rerun viewer (``--web``: Rerun's web viewer on 127.0.0.1).

The ``rerun`` command is a Python wrapper that spawns the real viewer binary:
we start that binary directly when the installed ``rerun_cli`` package has it,
in its own process group, stopped as a group on exit, and (on Linux) killed by
the kernel if this process dies first (``PR_SET_PDEATHSIG``): a served file
keeps a core busy even while nobody watches, so an orphaned viewer is a leak.  A recording whose
console was killed mid-write is salvaged first (complete frames only).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "run", "viewer_command"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.rrd", help="a trial recording")
    p.add_argument("--web", action="store_true", help="serve Rerun's web viewer instead of opening the native one")
    p.add_argument("--bind", default="127.0.0.1", help="address of the web viewer and its gRPC server (default 127.0.0.1)")
    p.add_argument("--web-port", type=int, default=9090, help="HTTP port of the web viewer (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876, help="gRPC port that serves the recording to the web viewer (default 9876)")
    p.add_argument("--open", action="store_true", help="with --web: also open a local browser")
    p.add_argument("--duration", type=float, default=None, help="stop serving after this many seconds (default: until Ctrl-C)")


def _viewer_binary() -> str:
    """The real viewer binary shipped in ``rerun_cli`` (no wrapper process), else the ``rerun`` on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    except ImportError:
        pass
    return shutil.which("rerun") or "rerun"


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Ask the kernel to SIGKILL the viewer when the process that started it dies (Linux only)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def viewer_command(path: str, *, web: bool, bind: str = "127.0.0.1", web_port: int = 9090, grpc_port: int = 9876) -> list[str]:
    """The viewer command line for ``path``."""
    exe = _viewer_binary()
    if not web:  # the native viewer also runs a gRPC server (default 0.0.0.0): keep it on ``bind``
        return [exe, "--bind", bind, path]
    return [exe, "--web-viewer", "--bind", bind, "--web-viewer-port", str(web_port), "--port", str(grpc_port), path]


def _stop_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(3.0)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(2.0)


def run(args: argparse.Namespace) -> int:
    from console.recording.recorder import salvage_rrd

    path = Path(args.file)
    if not path.is_file():
        print(f"mipexo replay: no such file: {path}", file=sys.stderr)
        return 2
    try:
        readable, cut = salvage_rrd(path)
    except ValueError as exc:
        print(f"mipexo replay: {exc}", file=sys.stderr)
        return 2
    if cut:
        print(f"{path} ends in an incomplete frame ({cut} bytes, the console stopped mid-write); replaying {readable}")
    if not args.web and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print(f"mipexo replay: no display for the native viewer (DISPLAY and WAYLAND_DISPLAY are unset); use `mipexo replay {path} --web` to serve the web viewer on {args.bind}", file=sys.stderr)
        return 2
    cmd = viewer_command(str(readable), web=args.web, bind=args.bind, web_port=args.web_port, grpc_port=args.grpc_port)
    env = dict(os.environ)
    if args.web and not args.open:
        env["BROWSER"] = "true"  # the viewer would open a browser otherwise
    def _term(signum, frame) -> None:  # SIGTERM too must stop the viewer's process group
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _term)
    try:
        # the main thread starts it, so PDEATHSIG fires only when this whole process ends
        proc = subprocess.Popen(cmd, env=env, start_new_session=True, preexec_fn=_die_with_parent if sys.platform == "linux" else None)
    except FileNotFoundError:
        signal.signal(signal.SIGTERM, previous)
        print("mipexo replay: the `rerun` command is missing (pip install rerun-sdk)", file=sys.stderr)
        return 2
    if args.web:
        host = "127.0.0.1" if args.bind in ("127.0.0.1", "0.0.0.0", "::") else args.bind
        print(f"Rerun web viewer: http://{host}:{args.web_port}/?url=rerun%2Bhttp://{host}:{args.grpc_port}/proxy", flush=True)
        print("Ctrl-C stops.", flush=True)
    try:
        if args.duration is not None:
            deadline = time.monotonic() + args.duration
            while proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
        else:
            proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        _stop_group(proc)
        signal.signal(signal.SIGTERM, previous)
    return 0

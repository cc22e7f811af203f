"""Start-up checks of ``mipexo serve``: everything a URL would promise, checked before one is printed.

Each check raises :class:`PreflightError` with one line that names what to change.
"""

from __future__ import annotations

import os
import socket
import tempfile
from pathlib import Path
from urllib.parse import urlsplit

__all__ = ["PreflightError", "check_port", "check_plant", "check_recordings", "check_can", "check_all"]


class PreflightError(RuntimeError):
    """A start-up setting that cannot work; the message is one line."""


def check_port(host: str, port: int, *, flag: str) -> None:
    """``port`` can be bound on ``host`` (and is in 1..65535)."""
    if not isinstance(port, int) or not 1 <= port <= 65535:
        raise PreflightError(f"{flag} {port}: must be a port number in 1..65535")
    fam = socket.AF_INET6 if ":" in host.strip("[]") else socket.AF_INET
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host.strip("[]"), port))
        except socket.gaierror:
            raise PreflightError(f"--host {host}: not an address of this machine") from None
        except OSError as exc:
            if exc.errno in (98, 48):  # EADDRINUSE (Linux, macOS)
                raise PreflightError(f"{flag} {port}: port {port} on {host} is in use (another console? choose another {flag})") from None
            raise PreflightError(f"{flag} {port}: cannot bind {host}:{port} ({exc.strerror})") from None


def check_plant(name: str) -> None:
    from backend.plant import plant_names

    if name not in plant_names():
        raise PreflightError(f"--plant {name}: unknown plant (one of {', '.join(plant_names())})")


def check_recordings(path: str | os.PathLike) -> None:
    """The recordings folder exists (or can be made) and is writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise PreflightError(f"--recordings {p}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".mipexo-write-test-"):
            pass
    except OSError as exc:
        raise PreflightError(f"--recordings {p}: cannot write there ({exc.strerror}); choose a writable folder") from None


def check_can(interface: str | None, channel: str | None, *, timeout: float = 1.0) -> None:
    """The CAN channel can be reached: a ``remote`` server answers TCP, a ``socketcan`` device exists."""
    if interface is None:
        raise PreflightError("--plant can needs --can-interface (remote, socketcan, virtual) and --can-channel")
    if interface == "virtual":
        return
    if not channel:
        raise PreflightError(f"--can-interface {interface} needs --can-channel (e.g. ws://127.0.0.1:54701/ or can0)")
    if interface == "remote":
        u = urlsplit(channel)
        if u.scheme not in ("ws", "wss", "tcp") or not u.hostname:
            raise PreflightError(f"--can-channel {channel}: expected ws://HOST:PORT/ for the remote interface")
        port = u.port or (443 if u.scheme == "wss" else 80)
        try:
            socket.create_connection((u.hostname, port), timeout=timeout).close()
        except OSError as exc:
            raise PreflightError(f"--can-channel {channel}: nothing answers at {u.hostname}:{port} ({exc.strerror or exc}); start the rig or `mipexo rig-emulator`") from None
    elif interface == "socketcan":
        if not Path(f"/sys/class/net/{channel}").exists():
            raise PreflightError(f"--can-channel {channel}: no such CAN device (ip link show; bring it up with ip link set {channel} up type can bitrate 1000000)")


def check_all(args, plant_kwargs: dict) -> None:
    """Every start-up check of ``mipexo serve`` ``args``."""
    check_plant(args.plant)
    check_port(args.host, args.api_port, flag="--api-port")
    check_port(args.host, args.viser_port, flag="--viser-port")
    if args.api_port == args.viser_port:
        raise PreflightError(f"--api-port and --viser-port are both {args.api_port}: give them different ports")
    check_recordings(args.recordings)
    if args.plant == "can":
        check_can(plant_kwargs.get("interface"), plant_kwargs.get("channel"))

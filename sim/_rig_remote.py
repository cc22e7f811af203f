"""The rig emulator on the network: a python-can-remote server bound to loopback, and a bridge to a local bus."""

from __future__ import annotations

import contextlib
import ipaddress
import struct
import threading
import time

import can

from backend.params import ParameterError

from .rig_emulator import RigEmulator

__all__ = ["RemoteRigServer", "RemoteBridge"]


def _check_loopback(owner: str, host: str) -> None:
    try:
        loop = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loop = host == "localhost"
    if not loop:
        raise ParameterError(owner, host, "a loopback address (127.0.0.1, ::1, localhost)")


_BIN = struct.Struct(">dIBB")  # python-can-remote "can.binary+json.v1": timestamp, id, dlc, flags


class _ClientBus(can.BusABC):
    """A python-can-remote client's websocket, seen from the rig as its bus.

    ``recv`` reads the client's frames; ``send`` writes frames to it, and
    inside :meth:`batch` collects them for one ``sendall`` (the rig cycle).
    """

    def __init__(self, ws, proto, name: str) -> None:
        self._ws = ws
        self._proto = proto
        self._sock = ws.socket
        self._binary = bool(getattr(proto, "_use_binary", False))
        self._local = threading.local()
        self.closed = threading.Event()
        self.channel_info = name
        super().__init__(channel=name)

    def _recv_internal(self, timeout):
        if self.closed.is_set():
            time.sleep(min(timeout if timeout is not None else 0.05, 0.05))
            return None, False
        from can_remote.websocket import WebsocketClosed

        try:
            ev = self._proto.recv(timeout)
        except (WebsocketClosed, OSError, ValueError):
            self.closed.set()
            return None, False
        return (ev if isinstance(ev, can.Message) else None), False

    def send(self, msg: can.Message, timeout=None) -> None:
        if not self._binary:
            self._proto.send_msg(msg)
            return
        flags = (1 if msg.is_extended_id else 0) | (2 if msg.is_remote_frame else 0) | (4 if msg.is_error_frame else 0) | (8 if msg.is_fd else 0)
        data = bytes(msg.data)
        frame = bytearray((0x82, 1 + _BIN.size + len(data), 1))
        frame += _BIN.pack(msg.timestamp, msg.arbitration_id, msg.dlc, flags)
        frame += data
        buf = getattr(self._local, "buf", None)
        if buf is not None:
            buf += frame
        else:
            self._write(frame)

    def _write(self, data: bytes) -> None:
        ws = self._ws
        with ws._send_lock:
            if ws.closed or self.closed.is_set():
                raise can.CanOperationError("the host's websocket is closed")
            self._sock.sendall(data)

    @contextlib.contextmanager
    def batch(self):
        """Frames sent inside go out in one write at the end (nested: the outer one writes)."""
        if not self._binary or getattr(self._local, "buf", None) is not None:
            yield
            return
        self._local.buf = bytearray()
        try:
            yield
        finally:
            buf, self._local.buf = self._local.buf, None
            if buf:
                self._write(buf)

    def shutdown(self) -> None:
        self.closed.set()
        super().shutdown()


class RemoteRigServer:
    """The rig emulator as a python-can-remote server on a loopback address, one host at a time.

    A host connects exactly as to any python-can-remote server
    (``can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/")``), but
    no ``virtual`` channel sits between: the emulator's one reader thread reads
    the host's frames from the websocket, steps the simulation and writes the
    answering cycle back in a single ``sendall``.  That takes two thread
    hand-offs (and two message copies) out of every cycle, compared with
    :class:`RemoteBridge`.  One host at a time: a second client that
    connects while the first is connected is refused (a python-can-remote
    ``error`` event, so its ``can.Bus(...)`` raises ``RemoteError`` with the
    reason) and counted in :attr:`refused` and the emulator's
    ``counters["refused_hosts"]``; the first host keeps the rig.

    Args:
        emulator: a RigEmulator built with ``interface=None``; it serves a host once both it is started and the host is connected.
        host: loopback address to bind (``127.0.0.1`` or ``::1``).
        port: TCP port (0: any free one; see :attr:`port`).
    """

    def __init__(self, emulator: RigEmulator, host: str = "127.0.0.1", port: int = 0) -> None:
        _check_loopback("RemoteRigServer.host", host)
        from can_remote.protocol import RemoteProtocolBase
        from can_remote.server import ClientRequestHandler, RemoteServer
        from can_remote.websocket import WebSocket, get_accept_key

        self.emulator = emulator
        self.refused = 0
        """Clients refused because another host was connected."""
        self._closing = threading.Event()
        self._client_lock = threading.Lock()
        self._client: _ClientBus | None = None
        outer = self

        class _Handler(ClientRequestHandler):
            def start_websocket(self) -> None:
                self.send_response(101)
                self.send_header("Upgrade", "WebSocket")
                self.send_header("Connection", "Upgrade")
                self.send_header("Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"]))
                offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", "can.json.v1").split(",")]
                protocol = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
                self.send_header("Sec-WebSocket-Protocol", protocol)
                self.end_headers()
                ws = WebSocket(None, protocol, sock=self.request)
                proto = RemoteProtocolBase(ws)
                event = proto.recv(5.0)
                if not isinstance(event, dict) or event.get("type") != "bus_request":
                    return
                def refuse(holder: _ClientBus) -> None:
                    outer.refused += 1
                    emu = outer.emulator
                    emu.counters["refused_hosts"] += 1
                    why = f"rig emulator busy: paired with another host ({holder.channel_info.rsplit(' ', 1)[-1]}); {self.address_string()} refused"
                    emu.events.append(why)
                    try:
                        proto.send("error", why)
                        ws.close(1008, "rig busy")
                    except OSError:
                        pass

                with outer._client_lock:
                    old = outer._client
                # a host that has just disconnected (a trial's stop) is let go first
                if old is not None and not old.closed.wait(0.5):
                    refuse(old)
                    return
                bus = _ClientBus(ws, proto, f"mipexo rig emulator for {self.address_string()}")
                with outer._client_lock:
                    holder = outer._client
                    if holder is not None and holder is not old and not holder.closed.is_set():
                        refused_by = holder  # another client claimed the rig meanwhile
                    else:
                        refused_by = None
                        outer._client = bus
                if refused_by is not None:
                    refuse(refused_by)
                    return
                proto.send("bus_response", {"channel_info": "mipexo rig emulator"})
                outer.emulator.attach(bus)
                try:
                    while not bus.closed.wait(0.2) and not outer._closing.is_set():
                        pass
                finally:
                    with outer._client_lock:
                        if outer._client is bus:
                            outer._client = None
                    outer.emulator.detach(bus)
                    bus.shutdown()
                    try:
                        ws.close()
                    except OSError:
                        pass

        self.server = RemoteServer(host, port)
        self.server.RequestHandlerClass = _Handler
        self.server.handle_error = self._handle_error  # a client that hangs up mid-request: one line, not a traceback
        self.host = host
        self.port = int(self.server.server_address[1])
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.1}, name="can-remote", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/"

    def _handle_error(self, request, client_address) -> None:
        import sys

        exc = sys.exc_info()[1]
        self.emulator.events.append(f"connection from {client_address[0]}:{client_address[1]} failed: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        self._closing.set()
        self.server.shutdown()
        self.server.server_close()
        self._thread.join(1.0)


class RemoteBridge:
    """A python-can-remote server on a loopback address, bridging a ``virtual`` channel to websocket clients.

    The emulator sits on ``can.Bus(interface="virtual", channel=channel)`` in
    this process; a host connects with ``can.Bus(interface="remote",
    channel=f"ws://127.0.0.1:{port}/")``.  Only loopback addresses are accepted.

    Args:
        host: loopback address to bind (``127.0.0.1`` or ``::1``).
        port: TCP port (0: any free one; see :attr:`port`).
        channel: the virtual channel served.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, channel: str = "mipexo-rig") -> None:
        _check_loopback("RemoteBridge.host", host)
        from can_remote.server import RemoteServer

        self.channel = channel
        self.server = RemoteServer(host, port, channel=channel, interface="virtual")
        self.host = host
        self.port = int(self.server.server_address[1])
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.1}, name="can-remote", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/"

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self._thread.join(1.0)

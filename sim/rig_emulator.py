"""The rig emulator: a SimPlant behind the mipexo CAN protocol, with fault injection.

It plays the ``RIG`` node of ``assets/can/mipexo.dbc``: it takes
TorqueCommand frames (checked with the same codec as the host: CRC, length,
range, alive counter) and answers with PilotState, GaitEvent (on change and
every ``gait_every`` steps), RigHeartbeat and JointState, in that order, so
JointState closes each cycle.

Clocks:
    ``command`` (default): one simulation step per valid TorqueCommand, so an
        offline (lockstep) engine and the emulator advance together and a
        trial over CAN is the trial on the direct SimPlant, frame for frame.
        A HostHeartbeat ``Boot`` restarts the simulation at t = 0 and
        publishes the initial state.
    ``wall``: a free-running 1/dt clock, as a real rig; the newest valid
        command is held, and no valid command for ``cmd_timeout_steps`` steps
        zeroes the torque (the rig's own watchdog).

Faults (:meth:`RigEmulator.inject`), on the frames the rig sends:
    ``drop``     drop frames of ``messages`` (default JointState) with probability ``prob``
    ``delay``    hold cycle frames back by ``steps`` steps
    ``corrupt``  break the checksum of ``messages``
    ``freeze``   stop the alive counter of ``messages``
    ``silent``   send nothing at all
    ``garbage``  also send ``per_step`` malformed frames per step (unknown and
                 extended IDs, wrong lengths, random payloads on the rig's IDs)

Threads: one reader thread (and in ``wall`` mode one clock thread); every
public method may be called from any thread.
"""

from __future__ import annotations

import contextlib
import ipaddress
import math
import random
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from backend.can_rig import AliveCheck, BusReader, Codec, load_dbc
from backend.can_rig._plant import HOST_STATE
from backend.params import ParameterError, Validated, choice, param
from backend.types import STATUS_ESTOP, Command

from .plant import SimPlant

__all__ = ["EmulatorConfig", "RigEmulator", "FAULTS", "RemoteBridge", "RIG_FAULT", "tune_process", "freeze_gc", "DEFAULT_RT_PRIORITY", "RemoteRigServer"]

DEFAULT_RT_PRIORITY = 40
"""SCHED_FIFO priority ``mipexo rig-emulator`` asks for: below the engine process's 50, so on a
shared machine the real host's control thread still wins, and above every SCHED_OTHER task."""

FAULTS = ("drop", "delay", "corrupt", "freeze", "silent", "garbage")

# RigHeartbeat.FaultCode
RIG_FAULT = {"none": 0, "command_timeout": 1, "host_heartbeat_lost": 2, "estop": 3, "invalid_command": 4}

_CYCLE = ("PilotState", "GaitEvent", "RigHeartbeat", "JointState")


@dataclass(frozen=True)
class EmulatorConfig(Validated):
    """How the emulated rig behaves (steps are emulator periods of ``dt``)."""

    clock: str = choice("command", ("command", "wall"), doc="command: one step per TorqueCommand (lockstep); wall: free-running 1/dt")
    dt: float = param(1e-3, lo=1e-4, hi=0.02, unit="s", doc="simulation step")
    heartbeat_every: int = param(10, lo=1, hi=100_000, doc="RigHeartbeat every this many steps")
    gait_every: int = param(10, lo=1, hi=100_000, doc="GaitEvent every this many steps (and on every change)")
    cmd_timeout_steps: int = param(20, lo=1, hi=1_000_000, doc="wall clock: no valid TorqueCommand for this many steps -> zero torque")
    host_timeout_steps: int = param(0, lo=0, hi=1_000_000, doc="wall clock: no HostHeartbeat for this many steps -> rig fault until the host boots again (0: off)")
    max_counter_delta: int = param(2, lo=1, hi=14, doc="largest accepted AliveCounter step of host frames")
    stance_fraction: float = param(0.6, lo=0.05, hi=0.95, doc="part of a gait cycle the foot is on the ground")
    seed: int = param(0, lo=0, hi=2**31 - 1, doc="fault-injection random seed")


@dataclass
class _Fault:
    kind: str
    messages: frozenset[str]
    prob: float = 1.0
    steps: int = 20
    per_step: int = 8
    start: int = 0
    stop: int | None = None

    def active(self, step: int) -> bool:
        return step >= self.start and (self.stop is None or step < self.stop)


@dataclass
class _History:
    """One entry per simulation step: what the rig applied and the true state it reached."""

    step: list[int] = field(default_factory=list)
    t: list[float] = field(default_factory=list)
    tau: list[float] = field(default_factory=list)
    enable: list[bool] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)
    theta_h: list[float] = field(default_factory=list)

    def clear(self) -> None:
        for v in vars(self).values():
            v.clear()


class RigEmulator:
    """The simulated leg and pilot as a CAN node.

    Args:
        plant: the simulated leg (default: ``SimPlant()``); its ``dt`` should
            equal ``config.dt``.
        bus: an open bus to use (not shut down by :meth:`stop`); otherwise
            one is opened from ``interface``/``channel``.
        config: behaviour (clock, rates, watchdog); ``**options`` override fields.
        dbc_path: the DBC (default ``assets/can/mipexo.dbc``).
    """

    def __init__(
        self,
        plant: SimPlant | None = None,
        *,
        bus: can.BusABC | None = None,
        interface: str | None = "virtual",
        channel: str = "mipexo",
        config: EmulatorConfig | None = None,
        dbc_path: str | Path | None = None,
        bus_kwargs: dict[str, Any] | None = None,
        **options: Any,
    ) -> None:
        base = config if config is not None else EmulatorConfig()
        self.config: EmulatorConfig = base.replace(**options) if options else base
        self.plant = plant if plant is not None else SimPlant(dt=self.config.dt)
        self.codec = Codec(load_dbc(dbc_path), node="RIG")
        self._ids = {n: s.frame_id for n, s in self.codec.by_name.items()}
        self._rig_ids = [s.frame_id for s in self.codec.by_name.values() if "RIG" in s.senders]
        self._foreign_ids = [i for i in range(0x7FF) if i not in self.codec.by_id]
        self._external_bus = bus
        self._interface, self._channel, self._bus_kwargs = interface, channel, dict(bus_kwargs or {})
        self._bus: can.BusABC | None = None
        self._owned_bus: can.BusABC | None = None
        self._attach_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._lock = threading.RLock()  # simulation state (reader and clock threads)
        self._running = False
        self._threads: list[threading.Thread] = []
        self._reader: BusReader | None = None
        self._faults: dict[str, _Fault] = {}
        self._rng = random.Random(self.config.seed)
        self.history = _History()
        self.counters: dict[str, int] = {}
        self._reset_counters()
        self._reset_session()

    # -- lifecycle -------------------------------------------------------------
    def start(self) -> "RigEmulator":
        """Open the bus and start the threads (returns self).

        With ``interface=None`` and no ``bus`` no bus is opened: one comes
        with :meth:`attach` (a client of :class:`RemoteRigServer`).
        """
        if self._running:
            return self
        if self._external_bus is not None:
            self._bus = self._external_bus
        elif self._interface is not None:
            self._bus = can.Bus(interface=self._interface, channel=self._channel, **self._bus_kwargs)
            self._owned_bus = self._bus
        self._running = True
        if self._bus is not None:
            self._reader = BusReader(self._bus, self._handle, self._on_error, name="rig-rx").start()
        if self.config.clock == "wall":
            self._threads = [threading.Thread(target=self._clock_loop, name="rig-clock", daemon=True)]
            self._threads[0].start()
        return self

    def stop(self) -> None:
        """Stop the threads and close an owned bus.  Idempotent."""
        self._running = False
        if self._reader is not None:
            self._reader.stop()
            self._reader = None
        for th in self._threads:
            th.join(1.0)
        self._threads = []
        bus, self._bus = self._bus, None
        if bus is not None and bus is self._owned_bus:
            bus.shutdown()
        self._owned_bus = None

    def attach(self, bus: can.BusABC) -> None:
        """Serve ``bus`` from now on (a newly connected host), in place of the one before; not shut down here."""
        with self._attach_lock:
            old, self._reader = self._reader, None
            if old is not None:
                old.stop()
            self._bus = bus
            if self._running:
                self._reader = BusReader(bus, self._handle, self._on_error, name="rig-rx").start()

    def detach(self, bus: can.BusABC) -> None:
        """Stop serving ``bus`` (its host went away), if it is the one served."""
        with self._attach_lock:
            if self._bus is not bus:
                return
            reader, self._reader = self._reader, None
            self._bus = None
        if reader is not None:
            reader.stop()

    def __enter__(self) -> "RigEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- fault injection -------------------------------------------------------
    def inject(
        self,
        kind: str,
        *,
        messages: tuple[str, ...] | None = None,
        prob: float = 1.0,
        steps: int = 20,
        per_step: int = 8,
        at_step: int | None = None,
        duration: int | None = None,
    ) -> None:
        """Start fault ``kind`` (one of FAULTS) now or at step ``at_step``, for ``duration`` steps (None: until cleared).

        Args:
            messages: frames it applies to (drop, corrupt, freeze; default
                JointState; delay: default the cycle frames).
            prob: drop probability.
            steps: delay in steps.
            per_step: garbage frames per step.
        """
        if kind not in FAULTS:
            raise ParameterError("RigEmulator.inject.kind", kind, "one of " + ", ".join(FAULTS))
        if not (0.0 <= prob <= 1.0):
            raise ParameterError("RigEmulator.inject.prob", prob, "in [0, 1]")
        names = set(messages) if messages is not None else ({"PilotState", "GaitEvent", "JointState"} if kind == "delay" else {"JointState"})
        sent = {n for n, spec in self.codec.by_name.items() if "RIG" in spec.senders}
        unknown = names - sent
        if unknown:
            raise ParameterError("RigEmulator.inject.messages", sorted(unknown), "messages the rig sends: " + ", ".join(sorted(sent)))
        with self._lock:
            start = self._step if at_step is None else int(at_step)
            self._faults[kind] = _Fault(kind, frozenset(names), float(prob), int(steps), int(per_step), start, None if duration is None else start + int(duration))

    def clear(self, kind: str | None = None) -> None:
        """End one fault (or all)."""
        with self._lock:
            if kind is None:
                self._faults.clear()
            else:
                self._faults.pop(kind, None)

    def active_faults(self) -> list[str]:
        with self._lock:
            return [k for k, f in self._faults.items() if f.active(self._step)]

    def press_estop(self) -> None:
        """The rig's e-stop button: zero torque, Status e-stop bit, an EStop frame (repeated with each heartbeat)."""
        with self._lock:
            self._estop = True
            self._estop_source = 1
            self._send_estop()

    def release_estop(self) -> None:
        with self._lock:
            self._estop = False
            self._send_estop()

    # -- state -----------------------------------------------------------------
    @property
    def step(self) -> int:
        """Simulation steps since the last boot."""
        return self._step

    def _reset_counters(self) -> None:
        self.counters = dict.fromkeys(("rx_frames", "valid", "rejected", "unknown_id", "commands", "boots", "tx_frames", "suppressed", "garbage", "bus_error"), 0)

    def _reset_session(self) -> None:
        self._step = 0
        self._tx_alive: dict[str, int] = dict.fromkeys(self._ids, 0)
        self._alive = AliveCheck(self.config.max_counter_delta)
        self._cmd = (0.0, False, 0, -(10**9))  # tau, enable, command counter, step of the last valid command
        self._last_host_hb = 0
        self._rig_fault = 0
        self._estop = False
        self._estop_source = 0
        self._stride = 0
        self._gait_prev: tuple | None = None
        self._delayed: list[tuple[int, int, bytearray]] = []
        self._frozen: dict[str, int] = {}
        self._state = None

    # -- the simulation --------------------------------------------------------
    def _boot(self) -> None:
        """A host (re)connected: new session.  Command clock: the simulation restarts at t = 0."""
        with self._lock:
            self.counters["boots"] += 1
            if self.config.clock == "command":
                faults = self._faults
                self._reset_session()
                self._faults = {k: f for k, f in faults.items() if f.start > 0}  # scheduled faults survive a boot
                self.history.clear()
                self.plant.start()
                self._state = self.plant.read(0.0, self.config.dt)
                self._emit_cycle(self._state)
            else:
                self._alive.reset()
                self._rig_fault = 0
                self._last_host_hb = self._step

    def _applied(self) -> tuple[float, bool]:
        tau, enable, _, at = self._cmd
        if self._estop or self._rig_fault or not enable:
            return 0.0, False
        if self.config.clock == "wall" and self._step - at >= self.config.cmd_timeout_steps:
            return 0.0, False
        return tau, True

    def _advance(self) -> None:
        """One step of dt with the applied torque held, then publish the new state."""
        tau, enable = self._applied()
        self.plant.write(Command(tau=tau, enable=enable))
        self._step += 1
        t = self._step * self.config.dt
        state = self.plant.read(t, self.config.dt)
        self._state = state
        h, tr = self.history, self.plant.truth
        h.step.append(self._step)
        h.t.append(t)
        h.tau.append(tau)
        h.enable.append(enable)
        h.theta.append(tr.theta)
        h.theta_h.append(tr.theta_h)
        c = self.config
        if c.clock == "wall" and c.host_timeout_steps and self._step - self._last_host_hb >= c.host_timeout_steps and not self._rig_fault:
            self._rig_fault = RIG_FAULT["host_heartbeat_lost"]
        self._emit_cycle(state)

    def _gait(self, t: float, event: int) -> dict:
        pilot = self.plant.pilot
        frac = (pilot.phase(t) / (2.0 * math.pi)) % 1.0 if hasattr(pilot, "phase") else 0.0
        stance = frac < self.config.stance_fraction
        if event:
            self._stride = (self._stride + 1) & 0xFF
        prev_stance = self._gait_prev[2] if self._gait_prev is not None else stance
        toe_off = int(prev_stance and not stance)
        return {"HeelStrike_L": int(event), "ToeOff_L": toe_off, "Stance_L": int(stance), "StrideCount_L": self._stride}

    def _emit_cycle(self, state) -> None:
        batch = getattr(self._bus, "batch", None)  # RemoteRigServer: the whole cycle in one write
        if batch is None:
            self._emit_cycle_frames(state)
            return
        try:
            with batch():
                self._emit_cycle_frames(state)
        except Exception:
            self.counters["bus_error"] += 1

    def _emit_cycle_frames(self, state) -> None:
        step = self._step
        if self._delayed:
            due = [d for d in self._delayed if d[0] <= step]
            if due:
                self._delayed = [d for d in self._delayed if d[0] > step]
                for _, fid, data in due:
                    self._send_raw(fid, data)
        g = self._faults.get("garbage")
        if g is not None and g.active(step):
            self._send_garbage(g.per_step)
        self._emit("PilotState", {"ThighAngle": state.theta_h, "ThighVelocity": state.dtheta_h, "ShankAngle": math.nan, "CmdEcho": self._cmd[2]})
        gait = self._gait(state.t, state.gait_event)
        key = (gait["HeelStrike_L"], gait["ToeOff_L"], gait["Stance_L"], gait["StrideCount_L"])
        if step % self.config.gait_every == 0 or key != self._gait_prev:
            self._emit("GaitEvent", gait)
        self._gait_prev = key
        if step % self.config.heartbeat_every == 0:
            self._emit_heartbeat()
            if self._estop:
                self._send_estop()
        status = STATUS_ESTOP if self._estop else 0
        self._emit("JointState", {"Angle": state.theta, "Velocity": state.dtheta, "InteractionTorque": state.tau_h, "Status": status})

    def _emit_heartbeat(self) -> None:
        if self._rig_fault or self._estop:
            st, code = HOST_STATE["fault"], self._rig_fault or RIG_FAULT["estop"]
        else:
            st, code = (HOST_STATE["running"] if self._cmd[1] else HOST_STATE["ready"]), 0
        self._emit("RigHeartbeat", {"State": st, "FaultCode": code})

    def _send_estop(self) -> None:
        self._emit("EStop", {"EStopActive": int(self._estop), "Source": self._estop_source or 1})

    # -- frames out ------------------------------------------------------------
    def _emit(self, name: str, values: dict) -> None:
        step = self._step
        faults = self._faults
        f = faults.get("silent")
        if f is not None and f.active(step):
            self.counters["suppressed"] += 1
            return
        f = faults.get("freeze")
        if f is not None and f.active(step) and name in f.messages:
            alive = self._frozen.setdefault(name, self._tx_alive[name])
        else:
            self._frozen.pop(name, None)
            self._tx_alive[name] = alive = (self._tx_alive[name] + 1) & 0xF
        f = faults.get("drop")  # lost on the wire: its counter value is gone too
        if f is not None and f.active(step) and name in f.messages and (f.prob >= 1.0 or self._rng.random() < f.prob):
            self.counters["suppressed"] += 1
            return
        data = self.codec.encode(name, values, alive, sna_if_invalid=True)
        f = faults.get("corrupt")
        if f is not None and f.active(step) and name in f.messages:
            data[-1] ^= 0xA5
        f = faults.get("delay")
        if f is not None and f.active(step) and name in f.messages and f.steps > 0:
            self._delayed.append((step + f.steps, self._ids[name], data))
            return
        self._send_raw(self._ids[name], data)

    def _send_garbage(self, n: int) -> None:
        rng = self._rng
        for _ in range(n):
            r = rng.random()
            ext = False
            if r < 0.25:  # an ID nobody owns
                fid = rng.choice(self._foreign_ids)
                data = bytearray(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))
            elif r < 0.35:  # extended ID
                fid, ext = rng.getrandbits(29), True
                data = bytearray(rng.getrandbits(8) for _ in range(8))
            elif r < 0.65:  # a rig ID, wrong length
                fid = rng.choice(self._rig_ids)
                good = self.codec.by_id[fid].length
                dlc = rng.choice([d for d in range(9) if d != good])
                data = bytearray(rng.getrandbits(8) for _ in range(dlc))
            else:  # a rig ID, right length, random payload
                fid = rng.choice(self._rig_ids)
                data = bytearray(rng.getrandbits(8) for _ in range(self.codec.by_id[fid].length))
            self.counters["garbage"] += 1
            self._send_raw(fid, data, extended=ext)

    def _send_raw(self, fid: int, data: bytearray, *, extended: bool = False) -> None:
        bus = self._bus
        if bus is None:
            return
        msg = can.Message(arbitration_id=fid, data=data, is_extended_id=extended, timestamp=time.time())
        try:
            with self._send_lock:
                bus.send(msg)
            self.counters["tx_frames"] += 1
        except Exception:
            self.counters["bus_error"] += 1

    # -- frames in -------------------------------------------------------------
    def _on_error(self, exc: BaseException, where: str) -> None:
        self.counters["bus_error"] += 1

    def _handle(self, msg: can.Message) -> None:
        self.counters["rx_frames"] += 1
        fid = msg.arbitration_id
        kind, spec, values, alive = self.codec.check(fid, msg.data, is_extended=msg.is_extended_id, is_error=msg.is_error_frame, is_remote=msg.is_remote_frame)
        if kind is not None:
            self.counters["unknown_id" if kind == "unknown_id" else "rejected"] += 1
            return
        name = spec.name
        if name == "HostHeartbeat" and int(values["State"]) == HOST_STATE["boot"]:
            self.counters["valid"] += 1
            self._boot()
            self._alive.check(fid, alive)
            return
        kind, _ = self._alive.check(fid, alive)
        if kind is not None:
            self.counters["rejected"] += 1
            return
        self.counters["valid"] += 1
        with self._lock:
            if name == "TorqueCommand":
                self.counters["commands"] += 1
                self._cmd = (float(values["Torque_J0"]), bool(values["Enable"]), alive, self._step)
                if self.config.clock == "command" and self._state is not None:
                    self._advance()
            elif name == "HostHeartbeat":
                self._last_host_hb = self._step
            elif name == "EStop" and int(values["Source"]) == 0:
                self._estop = bool(values["EStopActive"])
                self._estop_source = 0

    def _clock_loop(self) -> None:
        dt = self.config.dt
        with self._lock:
            if self._state is None:
                self.plant.start()
                self._state = self.plant.read(0.0, dt)
        nxt = time.perf_counter()
        while self._running:
            nxt += dt
            now = time.perf_counter()
            if nxt > now:
                time.sleep(nxt - now)
            elif now - nxt > 5 * dt:  # fell behind (suspended): skip, do not burst
                nxt = now
            with self._lock:
                self._advance()


def tune_process(rt_priority: int = DEFAULT_RT_PRIORITY, *, switch_interval: float | None = 5e-5) -> str:
    """Scheduling for a timely 1 kHz rig; call it before this process starts any thread.  Returns what it got.

    Measured on the 2-core box against the console engine over python-can-remote
    (docs/CAN.md, "Live over the loopback transport"): the emulator's three
    threads in the cycle (websocket in, emulator, websocket out) lose the CPU
    to the engine's SCHED_FIFO threads, and hand the GIL to each other only
    when the default 5 ms switch interval runs out.  See also :func:`freeze_gc`.

    Args:
        rt_priority: SCHED_FIFO priority for this thread and every thread it
            (or a thread it starts) starts later: Linux keeps the policy per
            thread.  0: stay SCHED_OTHER.  Refused without the privilege: the
            process goes on as it was, and the answer says so.
        switch_interval: ``sys.setswitchinterval`` (s); None leaves it.
    """
    import sys

    notes = []
    if rt_priority > 0:
        from backend.realtime import try_realtime

        rt = try_realtime(rt_priority)
        notes.append(f"SCHED_FIFO {rt.priority}" if rt.policy == "SCHED_FIFO" else (rt.detail.split(",")[0] or rt.policy))
    else:
        notes.append("SCHED_OTHER")
    if switch_interval is not None:
        sys.setswitchinterval(switch_interval)
        notes.append(f"switch interval {switch_interval * 1e6:g} us")
    return ", ".join(notes)


def freeze_gc() -> str:
    """``gc.collect()`` then ``gc.freeze()``; call once everything long-lived is built.

    Everything alive then (modules, the DBC, numpy, the simulation) leaves the
    cyclic collector's view, so a later full (generation 2) collection scans
    only what the run allocates.  Without it that collection holds the GIL for
    ~18 ms about 3.3 s into every emulator run: a gap of ~20 periods.
    """
    import gc

    gc.collect()
    gc.freeze()
    return f"gc frozen ({gc.get_freeze_count()} objects)"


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
        flags = (1 if msg.is_extended_id else 0) | (2 if msg.is_remote_frame else 0) | (4 if msg.is_error_frame else 0)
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

    def kick(self, reason: str) -> None:
        """Close the connection from the rig's side (a close frame, then no more writes)."""
        self.closed.set()
        try:
            self._ws.close(1001, reason)
        except OSError:
            pass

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
    :class:`RemoteBridge`.  A second host replaces the first (a new session
    starts with its Boot heartbeat anyway).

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
                proto.send("bus_response", {"channel_info": "mipexo rig emulator"})
                bus = _ClientBus(ws, proto, f"mipexo rig emulator for {self.address_string()}")
                with outer._client_lock:
                    old, outer._client = outer._client, bus
                if old is not None:
                    old.kick("another host connected")  # its host sees the websocket close: can_bus_error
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
        self.host = host
        self.port = int(self.server.server_address[1])
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.1}, name="can-remote", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/"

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

"""The rig emulator: a SimPlant behind the mipexo CAN protocol, with fault injection.

It plays the ``RIG`` node of ``backend/assets/can/mipexo.dbc``: it takes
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

import random
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from backend.can_rig import AliveCheck, BusReader, Codec, load_dbc, load_pairing_key
from backend.params import ParameterError, Validated, choice, param
from backend.types import Command

from ._rig_frames import RIG_FAULT, RigFrames
from ._rig_session import RigSession, leg_identity
from .plant import SimPlant

__all__ = ["EmulatorConfig", "RigEmulator", "FAULTS", "RemoteBridge", "RIG_FAULT", "tune_process", "freeze_gc", "DEFAULT_RT_PRIORITY", "RemoteRigServer", "leg_identity"]


FAULTS = ("drop", "delay", "corrupt", "freeze", "silent", "garbage")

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
    host_timeout_s: float = param(0.0, lo=0.0, hi=60.0, unit="s", doc="command clock: no authenticated host frame for this long while the drive is enabled -> drive latched off (command_timeout; 0: off, as lockstep runs pause between ticks; mipexo rig-emulator uses 0.1)")
    session_timeout_s: float = param(0.5, lo=0.0, hi=600.0, unit="s", doc="a host heard within this long keeps the rig: another host's SessionRequest is refused (busy)")
    reject_limit: int = param(10, lo=0, hi=1_000_000, doc="this many rejected host frames within reject_window_s -> drive latched off (integrity; 0: off)")
    reject_window_s: float = param(0.1, lo=1e-3, hi=60.0, unit="s", doc="window of reject_limit")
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


class RigEmulator(RigFrames, RigSession):
    """The simulated leg and pilot as a CAN node.

    Args:
        plant: the simulated leg (default: ``SimPlant()``); its ``dt`` should
            equal ``config.dt``.
        bus: an open bus to use (not shut down by :meth:`stop`); otherwise
            one is opened from ``interface``/``channel``.
        config: behaviour (clock, rates, watchdog); ``**options`` override fields.
        dbc_path: the DBC (default ``backend/assets/can/mipexo.dbc``).
        pairing_key: the pre-shared pairing key (bytes) or its key file (None:
            the default key file, as :class:`~backend.can_rig.CanPlant`).
        rig_id: the rig's name in the session (at most 8 ASCII characters).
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
        pairing_key: bytes | str | Path | None = None,
        rig_id: str = "emulator",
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
        self._rig_fault = 0
        self._init_session(load_pairing_key(pairing_key), rig_id)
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
        self._start_host_watch()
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
        self.counters = dict.fromkeys(("rx_frames", "valid", "rejected", "rej_auth", "rej_replay", "rej_malformed", "unknown_id", "commands", "boots", "resets", "sessions", "refused_hosts", "latches", "unpaired", "tx_frames", "suppressed", "garbage", "bus_error"), 0)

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
            if self._bound:  # host frames stopped
                self._latch("command_timeout", f"no valid TorqueCommand for {self._step - at} steps")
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
            self._latch("host_heartbeat_lost", f"no HostHeartbeat for {self._step - self._last_host_hb} steps")
        self._emit_cycle(state)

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


from ._rig_process import DEFAULT_RT_PRIORITY, freeze_gc, tune_process  # noqa: E402  (re-exported)
from ._rig_remote import RemoteBridge, RemoteRigServer  # noqa: E402  (re-exported)

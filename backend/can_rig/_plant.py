"""CanPlant: the Plant interface over python-can and the mipexo DBC.

Threads: ``read``/``write``/``start``/``stop`` belong to the control thread.
One reader thread (``can-rx``) owns ``bus.recv``; it checks every frame
(CRC, length, range, SNA, alive counter, age), counts what it rejects, keeps
the newest valid value of each message and wakes ``read``.  It survives every
exception from the bus (python-can's Notifier does not: python-can #1667) and
reports it to the next ``read`` as a fault.  A second thread writes the CAN
log when one is open.  Nothing here sleeps on the control thread except the
bounded wait of ``read`` for a fresh JointState (``CanConfig.rx_wait``, 0 by
default: a live loop takes the newest state; a lockstep run against the
emulator waits for the answer to each command).

Safe state: a problem raises :class:`CanFault` (a
:class:`~backend.plant.PlantFault`) from ``read`` (or ``write``), once per
episode, with a reason whose first word is its ``name`` and a key of
``backend.safety.FAULT_CODES`` (``can_watchdog``, ``can_integrity``,
``can_bus_error``, ...).  The engine answers with ZERO_COMMAND, which goes out
as a TorqueCommand with ``Enable = 0``, and latches the fault until an explicit
reset.  While the episode lasts, ``read`` returns the last good state flagged
with a STATUS bit, so the recording goes on and a reset trips again.  This
class reports the present condition; the latch is the engine's.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import can
import numpy as np

from ..params import ParameterError
from ..plant import PlantFault
from ..types import STATUS_BUS_ERROR, STATUS_ESTOP, STATUS_SENSOR_FAULT, STATUS_STALE, ZERO_COMMAND, Command, PlantState
from ._codec import FOREIGN_KINDS, REJECT_KINDS, AliveCheck, Codec, CodecError, load_dbc
from ._config import CanConfig
from ._faults import FAULT_PREFIXES, HOST_STATE, CanFault, _Joint
from ._log import CanLog
from ._plant_io import CanPlantIO
from ._plant_session import CanPlantSession
from ._session import LegIdentity, load_pairing_key
from ._reader import BusReader

__all__ = ["CanConfig", "CanPlant", "CanFault", "HOST_STATE", "FAULT_PREFIXES"]

class CanPlant(CanPlantIO, CanPlantSession):
    """A rig on a CAN bus behind the :class:`~backend.plant.Plant` interface.

    Args:
        interface: python-can interface (``socketcan`` on a rig, ``virtual`` in
            tests, ``remote`` for the loopback emulator).
        channel: bus channel (``can0``; a virtual channel name;
            ``ws://127.0.0.1:54701/``).
        bitrate: bit rate (b/s), passed to the interface.
        dt: control period (s).
        config: timing and fault policy; ``**options`` override its fields
            by name (``create_plant("can", watchdog_periods=3)``).
        dbc_path: the DBC (default ``backend/assets/can/mipexo.dbc``).
        bus: an open bus to use instead of opening one (not shut down by
            :meth:`stop`).
        log_path: write every frame sent and received to this python-can log
            (``.blf`` or ``.log``) from :meth:`start` to :meth:`stop`.
        bus_kwargs: more keyword arguments for ``can.Bus``.
        pairing_key: the pre-shared pairing key (bytes) or its key file;
            None: ``$MIPEXO_CAN_PAIRING_KEY_FILE`` or
            ``~/.config/mipexo/can-pairing.key`` (created if missing).
        expect_leg: the leg the controller models; a rig that reports
            another is refused at :meth:`start` (``can_session``).  None:
            any leg (reported in :meth:`session_info`).
    """

    def __init__(
        self,
        *,
        interface: str = "virtual",
        channel: str = "mipexo",
        bitrate: int = 1_000_000,
        dt: float = 1e-3,
        config: CanConfig | None = None,
        dbc_path: str | Path | None = None,
        bus: can.BusABC | None = None,
        log_path: str | Path | None = None,
        bus_kwargs: dict[str, Any] | None = None,
        pairing_key: bytes | str | Path | None = None,
        expect_leg: LegIdentity | None = None,
        **options: Any,
    ) -> None:
        if bus is None and interface not in can.VALID_INTERFACES:
            raise ParameterError("CanPlant.interface", interface, "one of " + ", ".join(sorted(can.VALID_INTERFACES)))
        if not (isinstance(dt, (int, float)) and 1e-4 <= dt <= 0.02):
            raise ParameterError("CanPlant.dt", dt, "in [0.0001, 0.02] s")
        if not (isinstance(bitrate, int) and 10_000 <= bitrate <= 8_000_000):
            raise ParameterError("CanPlant.bitrate", bitrate, "an integer in [10000, 8000000] b/s")
        if expect_leg is not None and not isinstance(expect_leg, LegIdentity):
            raise ParameterError("CanPlant.expect_leg", expect_leg, "a backend.can_rig.LegIdentity or None")
        try:
            self._pairing_key = load_pairing_key(pairing_key)
        except (OSError, ValueError) as exc:
            raise ParameterError("CanPlant.pairing_key", str(pairing_key) if not isinstance(pairing_key, bytes) else "<bytes>", f"a key of at least 16 bytes or a readable key file of hex digits ({exc})") from None
        self.expect_leg = expect_leg
        self._tx_session_alive = 0
        base = config if config is not None else CanConfig()
        self.config: CanConfig = base.replace(**options) if options else base
        self.interface = interface
        self.channel = channel
        self.bitrate = bitrate
        self.dt = float(dt)
        self.codec = Codec(load_dbc(dbc_path), node="HOST")
        self._spec = self.codec.by_name
        self._id_js = self._spec["JointState"].frame_id
        self._id_ps = self._spec["PilotState"].frame_id
        self._id_gait = self._spec["GaitEvent"].frame_id
        self._id_hb = self._spec["RigHeartbeat"].frame_id
        self._id_estop = self._spec["EStop"].frame_id
        self._id_cmd = self._spec["TorqueCommand"].frame_id
        self._id_host_hb = self._spec["HostHeartbeat"].frame_id
        self._external_bus = bus
        self._bus: can.BusABC | None = None
        self._bus_kwargs = dict(bus_kwargs or {})
        self._log_path = Path(log_path) if log_path is not None else None
        self._log: CanLog | None = None
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()  # write() and send_estop() may come from different threads
        self._reader: BusReader | None = None
        self._running = False
        self.last_fault = ""
        """Reason of the last PlantFault raised (diagnostics; the latch is the engine's)."""
        self._reset_state()

    # -- state -----------------------------------------------------------------
    def _reset_state(self) -> None:
        c = self.config
        self.counters: dict[str, int] = dict.fromkeys(("rx_frames", "valid", "lost_frames", "tx_frames", "tx_errors", "bus_error", "log_errors", "sessions", "session_refused", "other_host") + REJECT_KINDS + FOREIGN_KINDS, 0)
        """Per-kind frame counts (reader thread writes, anyone reads): rx_frames = valid + rejects + unknown_id."""
        self._alive = AliveCheck(c.max_counter_delta)
        self._rejects = 0  # rejected frames on our IDs + error frames (reader)
        self._last_reject = ""
        self._js: _Joint | None = None
        self._pilot: tuple[int, float, float] | None = None  # (seq, angle, velocity)
        self._gait: tuple[int, int, bool] | None = None  # (stride count L, heel strike bit, stance L)
        self._rig_hb: tuple[int, int, int] | None = None  # (seq, state, fault code)
        self._rig_estop: tuple[bool, int] = (False, 0)
        self._bus_error: str | None = None
        self._seq = 0
        self._cycle_stale = False
        self._cycle_echo: int | None = None
        # control-thread state
        self._consumed_js = 0
        self._seen_js = 0
        self._consumed_ps = 0
        self._consumed_hb = 0
        self._missed = 0
        self._missed_pilot = 0
        self._hb_age = 0
        self.max_missed = 0
        self._rej_seen = 0
        self._rej_window: deque[int] = deque(maxlen=c.watchdog_periods)
        self._rate_window: deque[int] = deque(maxlen=c.reject_rate_periods)
        self._rate_sum = 0
        # the session (reader thread writes _offer; start() the rest)
        self._secure = None
        self._offer = None
        self._host_nonce: bytes | None = None
        self.rig_id: str | None = None
        self.rig_leg: LegIdentity | None = None
        self._rig_rejects = (0, 0, 0)  # the rig's rejects of our frames (auth, replay, malformed), from RigHeartbeat
        self._reported_fault = False  # our HostHeartbeat says Fault (the engine writes ZERO_COMMAND)
        self._reset_grace = 0  # reads left in which a Fault RigHeartbeat may predate our Reset
        self._prev_stride: int | None = None
        self._tx_alive = 0
        self._tx_hb_alive = 0
        self._tx_estop_alive = 0
        self._tx_count = 0
        self._ticks = 0
        self._sent_at = [0.0] * 16
        self._rtt = np.zeros(self.config.rtt_samples)
        self._rtt_n = 0
        self._rtt_last = math.nan
        self._rtt_window_max = 0.0
        self._last_state: PlantState | None = None
        self._in_fault = ""  # reason of the fault episode in progress ("" while healthy)
        self._healthy = 1 << 30  # healthy reads since the last episode ended

    # -- Plant interface -------------------------------------------------------
    def start(self) -> None:
        """Open the bus, start the reader, announce the host (HostHeartbeat Boot), wait for the rig.

        Raises:
            PlantFault: ``can_bus_error`` if the bus cannot be opened,
                ``can_no_rig`` if no valid JointState arrives within start_timeout.
        """
        self.stop()
        self._reset_state()
        if self._external_bus is not None:
            self._bus = self._external_bus
        else:
            try:
                self._bus = can.Bus(interface=self.interface, channel=self.channel, bitrate=self.bitrate, **self._bus_kwargs)
            except Exception as exc:
                raise self._fault(f"can_bus_error: cannot open {self.interface}:{self.channel}: {type(exc).__name__}: {exc}") from exc
        if self._log_path is not None:
            self.start_log(self._log_path)
        if self.config.gc_freeze:
            # before the reader exists and before the first tick: everything alive now (modules,
            # the DBC, the engine that is about to run) leaves the cyclic collector's view
            gc.collect()
            gc.freeze()
        self._running = True
        self._reader = BusReader(self._bus, self._on_message, self._on_error, name="can-rx").start()
        self._pair()
        self._send_heartbeat("boot")
        deadline = time.perf_counter() + self.config.start_timeout
        with self._cond:
            while self._js is None:
                left = deadline - time.perf_counter()
                if left <= 0:
                    break
                self._cond.wait(left)
        if self._js is None:
            raise self._fault(f"can_no_rig: no valid JointState within {self.config.start_timeout:g} s on {self.interface}:{self.channel}")

    def read(self, t: float, dt: float) -> PlantState:
        """The newest valid rig state.

        Raises:
            CanFault: when a stale, corrupt or faulted condition starts (see
                :meth:`_problem`); while it lasts, the held state flagged with a STATUS bit.
        """
        c = self.config
        self._ticks += 1
        if self._seen_js == (self._js.seq if self._js is not None else 0) and c.rx_wait > 0:
            # once the watchdog has tripped, wait at most one period: a silent rig must not stall the loop
            deadline = time.perf_counter() + (c.rx_wait if self._missed < c.watchdog_periods else min(c.rx_wait, self.dt))
            with self._cond:
                while self._js is None or self._js.seq == self._seen_js:
                    left = deadline - time.perf_counter()
                    if left <= 0:
                        break
                    self._cond.wait(left)
        js, pilot, gait, hb = self._js, self._pilot, self._gait, self._rig_hb
        self._seen_js = js.seq if js is not None else 0  # also on a fault path below: the next read waits for a newer one
        if js is not None and js.seq != self._consumed_js:  # missed_periods stays true on the fault paths too
            self._consumed_js = js.seq
            self._missed = 0
        else:
            self._missed += 1
            self.max_missed = max(self.max_missed, self._missed)
        # faults the reader saw, most specific first
        err = self._bus_error
        if err is not None:
            self._bus_error = None
            return self._problem(t, f"can_bus_error: {err}", STATUS_BUS_ERROR)
        active, source = self._rig_estop
        if active:
            return self._problem(t, f"can_estop: e-stop frame from the rig (source {source})", STATUS_ESTOP)
        if self._reset_grace:
            self._reset_grace -= 1
            if hb is not None and hb[1] != HOST_STATE["fault"]:
                self._reset_grace = 0  # the rig confirmed the reset
        if hb is not None and hb[1] == HOST_STATE["fault"] and not self._reset_grace:
            return self._problem(t, f"can_rig_fault: rig reports fault code {hb[2]}", STATUS_SENSOR_FAULT)
        rej = self._rejects
        self._rej_window.append(rej - self._rej_seen)
        self._rej_seen = rej
        if c.reject_limit and sum(self._rej_window) >= c.reject_limit:
            return self._problem(t, f"can_integrity: {sum(self._rej_window)} frames rejected within {c.watchdog_periods} periods (last: {self._last_reject})", STATUS_BUS_ERROR)
        rw = self._rate_window
        self._rate_sum += self._rej_window[-1] - (rw[0] if len(rw) == rw.maxlen else 0)
        rw.append(self._rej_window[-1])
        if c.reject_rate_limit and self._rate_sum >= c.reject_rate_limit:
            return self._problem(t, f"can_reject_rate: {self._rate_sum} frames rejected within {c.reject_rate_periods} periods, a sustained rate (last: {self._last_reject})", STATUS_BUS_ERROR)
        # watchdogs (missed periods counted above, on every path)
        if self._missed:
            if self._missed >= c.watchdog_periods:
                why = f" (last rejected: {self._last_reject})" if self._last_reject else ""
                return self._problem(t, f"can_watchdog: no valid JointState for {self._missed} periods{why}", STATUS_STALE)
        if c.pilot_watchdog_periods:
            if pilot is not None and pilot[0] != self._consumed_ps:
                self._consumed_ps = pilot[0]
                self._missed_pilot = 0
            else:
                self._missed_pilot += 1
                if self._missed_pilot >= c.pilot_watchdog_periods:
                    return self._problem(t, f"can_watchdog: no valid PilotState for {self._missed_pilot} periods", STATUS_STALE)
        if c.heartbeat_timeout_periods:
            if hb is not None and hb[0] != self._consumed_hb:
                self._consumed_hb = hb[0]
                self._hb_age = 0
            else:
                self._hb_age += 1
                if self._hb_age >= c.heartbeat_timeout_periods:
                    return self._problem(t, f"can_heartbeat_lost: no valid RigHeartbeat for {self._hb_age} periods", STATUS_STALE)
        # the state
        event, stance = 0, False
        if gait is not None:
            stride, heel, stance = gait
            if self._prev_stride is None:
                event = heel
            elif stride != self._prev_stride:
                event = 1
            self._prev_stride = stride
        th_h, dth_h = (pilot[1], pilot[2]) if pilot is not None else (math.nan, math.nan)
        state = PlantState(t=t, theta=js.angle, dtheta=js.velocity, theta_h=th_h, dtheta_h=dth_h, tau_h=js.tau_h, gait_event=event, stance=stance, status=js.status)
        self._last_state = state
        if self._in_fault:
            self._in_fault = ""
            self._healthy = 0
        self._healthy += 1
        return state

    def _problem(self, t: float, reason: str, status: int) -> PlantState:
        """Raise PlantFault once per episode; while it lasts, return the held state flagged with ``status``.

        The engine latches the first PlantFault and publishes nothing on that
        tick; the flagged states after it keep the recording going (and trip
        Safety's plant_status check should anyone reset while the cause lasts).
        """
        if not self._in_fault:
            self._in_fault = reason
            if self._healthy >= self.config.watchdog_periods:  # a new episode, not a flicker of the last one
                raise self._fault(reason)
        last = self._last_state
        if last is None:
            return PlantState(t=t, theta=math.nan, dtheta=math.nan, status=status)
        return PlantState(t=t, theta=last.theta, dtheta=last.dtheta, theta_h=last.theta_h, dtheta_h=last.dtheta_h, tau_h=last.tau_h, gait_event=0, stance=last.stance, status=last.status | status)

    def write(self, cmd: Command) -> None:
        """Send one TorqueCommand (and every ``heartbeat_every`` ticks a HostHeartbeat).

        Raises:
            PlantFault: ``can_torque_range`` (non-finite or outside the DBC
                range; a disabled zero command goes out instead),
                ``can_send_error`` (the bus refused the frame).
        """
        enable = bool(cmd.enable)
        tau = cmd.tau
        if isinstance(tau, np.ndarray):
            t0 = float(tau.flat[0]) if tau.size else 0.0
            t1 = float(tau.flat[1]) if tau.size > 1 else 0.0
        else:
            t0, t1 = float(tau), 0.0
        if not enable:
            t0 = t1 = 0.0
        self._tx_count += 1
        faulted = cmd is ZERO_COMMAND  # what the engine writes while a fault is latched
        if faulted and not self._reported_fault:
            self._reported_fault = True  # tell the rig at once: it latches its drive off
            self._send_heartbeat("fault")
        elif not faulted and self._reported_fault:
            self._reported_fault = False
        if self._tx_count % self.config.heartbeat_every == 0:
            self._send_heartbeat("fault" if faulted else "running" if enable else "ready")
        self._tx_alive = alive = (self._tx_alive + 1) & 0xF
        try:
            data = self.codec.encode("TorqueCommand", {"Torque_J0": t0, "Torque_J1": t1, "Enable": enable}, alive)
        except CodecError as exc:
            self._sent_at[alive] = 0.0
            self._send("TorqueCommand", self.codec.encode("TorqueCommand", {"Enable": 0}, alive))
            raise self._fault(f"can_torque_range: {exc}") from None
        self._sent_at[alive] = time.perf_counter()
        self._send("TorqueCommand", data)

    def stop(self) -> None:
        """Zero torque (Enable 0), HostHeartbeat Stopped, stop the threads, close the log and an owned bus.  Idempotent."""
        bus = self._bus
        if bus is not None and self._running:
            try:
                self._tx_alive = (self._tx_alive + 1) & 0xF
                self._send("TorqueCommand", self.codec.encode("TorqueCommand", {"Enable": 0}, self._tx_alive))
                self._send_heartbeat("stopped")
            except PlantFault:
                pass
        self._running = False
        if self._reader is not None:
            self._reader.stop()
            self._reader = None
        self.stop_log()
        if bus is not None and bus is not self._external_bus:
            try:
                bus.shutdown()
            except Exception:
                # e.g. python-can-remote's RemoteBus when the server closed the websocket first
                # (ValueError from select on a closed socket): the bus is gone either way, so
                # BusABC.__del__ must not try again at garbage collection
                if hasattr(bus, "_is_shutdown"):
                    bus._is_shutdown = True
        self._bus = None


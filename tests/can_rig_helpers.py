"""Shared by the CanPlant tests: a fresh virtual channel, the emulator on it, the lockstep option."""

from __future__ import annotations

import math
import uuid

import can
import numpy as np

from sim.pilots import make_pilot
from sim.plant import SimPlant
from sim.rig_emulator import RigEmulator

LOCKSTEP = dict(rx_wait=0.1)  # offline engine vs emulator thread: wait for the answer to each command


def _channel() -> str:
    return f"test-{uuid.uuid4().hex[:8]}-7654321"  # digits at the end: BLF channel numbering must cope




def _emulator(channel: str, pilot: str = "sine", **opts) -> RigEmulator:
    return RigEmulator(SimPlant(make_pilot(pilot)), channel=channel, **opts).start()


def _rmse(e) -> float:
    e = np.asarray(e)
    return math.sqrt(float(np.mean(e * e)))


class _FlakyBus(can.BusABC):
    """A bus whose recv raises on command (python-can #1667: the Notifier would die here)."""

    def __init__(self, channel: str) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel)
        self.raise_next = 0
        self.channel_info = f"flaky:{channel}"
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        if self.raise_next:
            self.raise_next -= 1
            raise can.CanOperationError("injected recv failure")
        return self._inner.recv(timeout), False

    def shutdown(self):
        self._inner.shutdown()
        super().shutdown()

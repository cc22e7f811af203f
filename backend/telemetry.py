"""Telemetry out of the engine process and commands into it.

* :class:`SampleRing` -- a single-writer, many-reader ring of fixed-size
  records in ``multiprocessing.shared_memory``.  The writer (the control
  thread) stores a record and then bumps a 64-bit write counter; it never waits
  and never knows whether anyone reads.  A reader keeps its own position,
  copies what is new, re-reads the counter and throws away (and *counts*) any
  record the writer may have overwritten meanwhile.  A slow reader loses data
  it reports; the engine never loses a deadline.
* :class:`StatusBlock` -- a few named float64 values (loop rate, period
  error, fault, trial, ...) published under a seqlock at ~10 Hz.
* :class:`CommandClient` / :class:`CommandServer` -- request/reply messages
  (plain dicts) over a ``multiprocessing`` pipe pair, plus fire-and-forget
  heartbeats.  The server runs in a small thread of the engine process and
  hands work to the control thread; the control thread itself never blocks on
  the pipe.

No UI, simulator or network imports here.
"""

from __future__ import annotations

import time
from multiprocessing import shared_memory
from typing import Iterable

import numpy as np

from .types import SAMPLE_FIELDS

__all__ = [
    "SAMPLE_DTYPE",
    "JOINTS",
    "JOINT_FIELDS",
    "JOINT_COLUMNS",
    "GAIT_COLUMNS",
    "ONE_DOF_TAIL",
    "sample_dtype",
    "joint_columns",
    "one_dof_tail",
    "STATUS_FIELDS",
    "SampleRing",
    "RingReader",
    "StatusBlock",
    "CommandClient",
    "CommandServer",
    "CommandError",
    "attach_shm",
]

JOINTS: tuple[str, ...] = ("hip", "knee")
"""Joint names of the two-link leg, in array order (the default per-joint columns)."""

JOINT_FIELDS: tuple[str, ...] = ("theta_h", "theta", "theta_hat", "tau_h", "tau_hat_h", "tau_c", "tau_cmd", "authority")
"""Per-joint quantities of a multi-joint record; column ``<field>_<joint>`` (as the per-joint CSV)."""

GAIT_COLUMNS: tuple[str, ...] = ("gait_phase", "stance", "speed")
"""Pilot's gait phase in [0, 2 pi) from its heel strike (simulated pilot; NaN otherwise), foot
contact (1 stance, 0 swing), walking speed (m/s; NaN without a walking pilot)."""


def joint_columns(joints: tuple[str, ...]) -> tuple[str, ...]:
    """``theta_h_<j>, theta_<j>, ..., authority_<j>`` for every joint ``j``, joint by joint."""
    return tuple(f"{f}_{j}" for j in joints for f in JOINT_FIELDS)


def sample_dtype(joints: tuple[str, ...] = JOINTS) -> np.dtype:
    """The ring record for a console whose legs have the per-joint columns of ``joints``.

    ``tick``: tick index within the trial (0, 1, ...); ``mono``: ``time.monotonic()``
    when the record was written (CLOCK_MONOTONIC, comparable across processes);
    then :data:`backend.types.SAMPLE_FIELDS`; ``gain_seq``: sequence number of the
    newest gain command the engine had applied; ``mode``: 1 MIP, 2 SAC (0 unknown);
    ``trial``: trial number; ``period_err``: lateness of this tick's wake-up (s).

    Then the multi-joint part: :func:`joint_columns` of ``joints`` and
    :data:`GAIT_COLUMNS`, ``n_joints`` (1: the 1-DOF leg) and ``leg`` (the
    console's code of the trial's leg).  A 1-DOF record has NaN in the per-joint
    columns; a multi-joint record carries its **first** joint in the scalar
    columns (``theta``, ``tau_h``, ...) as well, so that 1-DOF readers still see
    a meaningful joint, and NaN in the columns of joints its leg does not have.
    """
    return np.dtype(
        [("tick", "<i8"), ("mono", "<f8")]
        + [(f, "<f8") for f in SAMPLE_FIELDS]
        + [("gain_seq", "<i8"), ("mode", "<i4"), ("trial", "<i4"), ("period_err", "<f8")]
        + [(f, "<f8") for f in joint_columns(tuple(joints)) + GAIT_COLUMNS]
        + [("n_joints", "<i4"), ("leg", "<i4")]
    )


def one_dof_tail(joints: tuple[str, ...] = JOINTS, leg: int = 0) -> tuple:
    """The multi-joint part of a 1-DOF record of :func:`sample_dtype` ``(joints)`` (append to the 1-DOF fields)."""
    return (float("nan"),) * (len(JOINT_FIELDS) * len(joints) + len(GAIT_COLUMNS)) + (1, leg)


JOINT_COLUMNS: tuple[str, ...] = joint_columns(JOINTS)
"""``theta_h_hip, theta_hip, ..., authority_hip, theta_h_knee, ...`` (NaN in 1-DOF records)."""

SAMPLE_DTYPE = sample_dtype(JOINTS)
"""The default record (the two-link leg's joints); a console builds its own with :func:`sample_dtype`."""

ONE_DOF_TAIL: tuple = one_dof_tail(JOINTS)
"""The multi-joint part of a 1-DOF record of :data:`SAMPLE_DTYPE`."""

MODE_CODES = {"mip": 1, "sac": 2}

_MAGIC = 0x6D69706578_6F03  # "mipexo", version 3 (per-joint columns generated from the joint names)
_HDR = 8  # int64 header words: magic, capacity, write count, record size, 4 spare


def _release(shm: shared_memory.SharedMemory, owner: bool) -> None:
    """Close a mapping (tolerating exported views) and, for its owner, unlink the segment."""
    try:
        shm.close()
    except BufferError:
        pass
    if owner:
        try:
            shm.unlink()
        except FileNotFoundError:
            pass


def attach_shm(name: str, *, untrack: bool = True) -> shared_memory.SharedMemory:
    """Attach to an existing segment, by default without handing it to this process's resource tracker.

    Python < 3.13 registers even attached segments with the tracker, which then
    unlinks them when *this* process exits; the creator owns the segment.  A
    child started by ``multiprocessing`` shares its parent's tracker and must
    pass ``untrack=False`` (unregistering there would drop the parent's entry).
    """
    shm = shared_memory.SharedMemory(name=name, create=False)
    if not untrack:
        return shm
    try:
        from multiprocessing import resource_tracker

        resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    except Exception:
        pass
    return shm


class SampleRing:
    """The writer's side of the ring (or, with ``create=False``, an attached view).

    Args:
        capacity: records kept (rounded up to a power of two); 65536 is ~65 s at 1 kHz.
        name: shared-memory name to attach to (``create=False``) or to create.
        create: create a new segment (the owner unlinks it in :meth:`close`).
        untrack: when attaching, keep the segment out of this process's resource
            tracker (see :func:`attach_shm`).
        dtype: the record layout (default :data:`SAMPLE_DTYPE`; :func:`sample_dtype`), the same on both sides.
    """

    def __init__(self, capacity: int = 1 << 16, *, name: str | None = None, create: bool = True, untrack: bool = True, dtype: np.dtype | None = None) -> None:
        dtype = SAMPLE_DTYPE if dtype is None else np.dtype(dtype)
        self.dtype = dtype
        if create:
            cap = 1 << max(4, int(capacity - 1).bit_length())
            size = _HDR * 8 + cap * dtype.itemsize
            self.shm = shared_memory.SharedMemory(name=name, create=True, size=size)
        else:
            if name is None:
                raise ValueError("name is required to attach to a ring")
            self.shm = attach_shm(name, untrack=untrack)
        self.owner = create
        buf = self.shm.buf
        self.hdr = np.ndarray((_HDR,), dtype=np.int64, buffer=buf)
        if create:
            self.hdr[:] = 0
            self.hdr[0] = _MAGIC
            self.hdr[1] = cap
            self.hdr[3] = dtype.itemsize
        elif self.hdr[0] != _MAGIC or self.hdr[3] != dtype.itemsize:
            raise ValueError(
                f"shared memory {name!r} is not a mipexo sample ring of this version and layout "
                f"(record size {int(self.hdr[3])} bytes, this dtype {dtype.itemsize}: attach with the writer's sample_dtype(joints))"
            )
        self.capacity = int(self.hdr[1])
        self.mask = self.capacity - 1
        self.records = np.ndarray((self.capacity,), dtype=dtype, buffer=buf, offset=_HDR * 8)

    @property
    def name(self) -> str:
        return self.shm.name

    @property
    def written(self) -> int:
        """Records published so far (the write counter)."""
        return int(self.hdr[2])

    def publish(self, record: tuple) -> None:
        """Store one record (a tuple in :data:`SAMPLE_DTYPE` field order) and publish it.  Never blocks."""
        i = int(self.hdr[2])
        self.records[i & self.mask] = record
        self.hdr[2] = i + 1  # publish after the store (x86-TSO / aligned 64-bit store)

    def reader(self, *, from_start: bool = False) -> "RingReader":
        return RingReader(self, from_start=from_start)

    def close(self) -> None:
        """Drop the mapping; the owner also unlinks the segment."""
        self.records = None  # type: ignore[assignment]
        self.hdr = None  # type: ignore[assignment]
        _release(self.shm, self.owner)


class RingReader:
    """One consumer's position in a :class:`SampleRing`.

    Attributes:
        lost: records this reader could not keep (overwritten before it read them).
        read: records returned so far.
    """

    def __init__(self, ring: SampleRing, *, from_start: bool = False) -> None:
        self.ring = ring
        self.pos = max(0, ring.written - ring.capacity + 1) if from_start else ring.written
        self.lost = 0
        self.read = 0

    def poll(self, max_records: int | None = None) -> np.ndarray:
        """A copy of the records published since the last poll (oldest first)."""
        ring = self.ring
        cap = ring.capacity
        w = int(ring.hdr[2])
        r = self.pos
        if w - r > cap - 1:  # fell behind by more than the ring holds
            self.lost += w - (cap - 1) - r
            r = w - (cap - 1)
        if max_records is not None and w - r > max_records:
            w = r + max_records
        n = w - r
        if n <= 0:
            return ring.records[:0].copy()
        start = r & ring.mask
        end = start + n
        if end <= cap:
            out = ring.records[start:end].copy()
        else:
            out = np.concatenate((ring.records[start:], ring.records[: end - cap]))
        # the writer may have lapped us while we copied: records older than
        # (newest write) - capacity + 1 may be torn; drop and count them
        w2 = int(ring.hdr[2])
        bad = (w2 - cap + 1) - r
        if bad > 0:
            bad = min(bad, n)
            self.lost += bad
            out = out[bad:]
        self.pos = w
        self.read += len(out)
        return out

    def skip_to_newest(self) -> None:
        """Forget the backlog (not counted as lost: the caller chose to skip it)."""
        self.pos = self.ring.written


STATUS_FIELDS: tuple[str, ...] = (
    "seq_unused",
    "pid",
    "mono",
    "alive",
    "rate_set",
    "rate_achieved",
    "p50_s",
    "p99_s",
    "p999_s",
    "max_s",
    "overruns",
    "skipped",
    "loop_ticks",
    "rt_fifo",
    "trial_active",
    "trial",
    "trial_ticks",
    "trial_t",
    "fault_code",
    "mode",
    "gain_seq",
    "k_s",
    "k_d",
    "alpha",
    "lam",
    "learn_gain",
    "heartbeat_age_s",
    "saturated_ticks",
    "exceptions",
    "console_alive",
    # CAN plant only (backend.can_rig.REJECT_GROUPS): frames rejected by the host, and by the rig (its RigHeartbeat)
    "can_rej_auth",
    "can_rej_replay",
    "can_rej_stale",
    "can_rej_malformed",
    "can_rig_rej_auth",
    "can_rig_rej_replay",
    "can_rig_rej_malformed",
)
"""Named values of the engine status (all float64)."""


class StatusBlock:
    """A seqlock-protected array of named float64 values in shared memory (one writer)."""

    def __init__(
        self, *, name: str | None = None, create: bool = True, untrack: bool = True, fields: tuple[str, ...] = STATUS_FIELDS
    ) -> None:
        self.fields = fields
        self.index = {f: i for i, f in enumerate(fields)}
        size = 8 * (1 + len(fields))
        if create:
            self.shm = shared_memory.SharedMemory(name=name, create=True, size=size)
        else:
            if name is None:
                raise ValueError("name is required to attach to a status block")
            self.shm = attach_shm(name, untrack=untrack)
        self.owner = create
        self._seq = np.ndarray((1,), dtype=np.int64, buffer=self.shm.buf)
        self.values = np.ndarray((len(fields),), dtype=np.float64, buffer=self.shm.buf, offset=8)
        if create:
            self._seq[0] = 0
            self.values[:] = 0.0

    @property
    def name(self) -> str:
        return self.shm.name

    def write(self, values: dict[str, float]) -> None:
        """Publish ``values`` (a subset of the fields)."""
        self._seq[0] += 1  # odd: writing
        idx, arr = self.index, self.values
        for k, v in values.items():
            arr[idx[k]] = v
        self._seq[0] += 1

    def read(self, retries: int = 1000) -> dict[str, float]:
        """A consistent snapshot (retries while the writer is mid-update)."""
        for _ in range(retries):
            s1 = int(self._seq[0])
            if s1 & 1:
                time.sleep(0)
                continue
            snap = self.values.copy()
            if int(self._seq[0]) == s1:
                return dict(zip(self.fields, snap.tolist()))
        return dict(zip(self.fields, self.values.tolist()))

    def close(self) -> None:
        self._seq = None  # type: ignore[assignment]
        self.values = None  # type: ignore[assignment]
        _release(self.shm, self.owner)


def records_to_columns(records: np.ndarray, names: Iterable[str]) -> dict[str, np.ndarray]:
    """Column views of a record array (helper for recorders and tests)."""
    return {n: records[n] for n in names}


from .command_channel import CommandClient, CommandError, CommandServer  # noqa: E402  (re-exported)

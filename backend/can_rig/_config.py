"""CanConfig: the timing and fault policy of a CanPlant (validated; periods are control periods)."""

from __future__ import annotations

from dataclasses import dataclass

from ..params import Validated, param

__all__ = ["CanConfig"]


@dataclass(frozen=True)
class CanConfig(Validated):
    """Timing and fault policy of a CanPlant.  Periods are control periods (ticks)."""

    watchdog_periods: int = param(5, lo=1, hi=100, doc="no valid JointState for this many periods -> fault can_watchdog")
    pilot_watchdog_periods: int = param(5, lo=0, hi=100, doc="the same for PilotState (0: no pilot sensors required; theta_h NaN without them)")
    heartbeat_timeout_periods: int = param(50, lo=0, hi=1_000_000, doc="no valid RigHeartbeat for this many periods -> fault (0: off)")
    heartbeat_every: int = param(10, lo=1, hi=10_000, doc="send a HostHeartbeat every this many ticks")
    max_counter_delta: int = param(2, lo=1, hi=14, doc="largest accepted AliveCounter step (larger: counter_jump)")
    max_age: int = param(3, lo=0, hi=14, doc="a JointState answering a TorqueCommand older than this many periods is stale")
    reject_limit: int = param(10, lo=0, hi=1_000_000, doc="this many rejected frames within watchdog_periods -> fault can_integrity (0: off)")
    reject_rate_limit: int = param(25, lo=0, hi=1_000_000, doc="this many rejected frames within reject_rate_periods -> fault can_reject_rate: a sustained trickle (e.g. 1 malformed frame per ms) that never fills the short window (0: off)")
    reject_rate_periods: int = param(100, lo=1, hi=100_000, doc="window of reject_rate_limit (periods)")
    rx_wait: float = param(0.0, lo=0.0, hi=1.0, unit="s", doc="read() waits up to this long for a JointState newer than the last (0: live, take the newest; lockstep runs against the emulator want 0.05-0.1)")
    start_timeout: float = param(1.0, lo=0.0, hi=60.0, unit="s", doc="start() waits this long for the rig's first JointState")
    rtt_samples: int = param(200_000, lo=0, hi=10_000_000, doc="round-trip times kept for rtt_stats()")
    gc_freeze: bool = param(True, doc="start() runs gc.collect() and gc.freeze() before the reader starts, so a later full garbage collection (~10-15 ms with the GIL held in the engine process) scans only what the trial allocates")

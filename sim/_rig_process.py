"""Process tuning of a timely 1 kHz rig emulator: scheduling, switch interval, a frozen heap."""

from __future__ import annotations

__all__ = ["DEFAULT_RT_PRIORITY", "tune_process", "freeze_gc"]

DEFAULT_RT_PRIORITY = 40
"""SCHED_FIFO priority ``mipexo rig-emulator`` asks for: below the engine process's 50, so on a
shared machine the real host's control thread still wins, and above every SCHED_OTHER task."""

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

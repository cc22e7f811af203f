"""``mipexo bench --can``: tick -> TorqueCommand -> emulator -> JointState round trip.

Two transports, the same closed-loop MIP trial (lockstep engine, command-clocked
emulator): python-can ``virtual`` with the emulator in this process (goal:
p99 <= 1 ms), and the loopback transport -- ``mipexo rig-emulator`` as its own
process behind python-can-remote on 127.0.0.1.  The round trip is what
CanPlant measures itself: from ``bus.send`` of a TorqueCommand to the decode of
the JointState closing the rig cycle that answers it (PilotState.CmdEcho).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
import uuid

import numpy as np

GOAL_P99_MS = 1.0


def _trial(plant, ticks: int) -> dict:
    from sim.scenarios import build_engine

    eng = build_engine(controller="mip", pilot="sine", plant=plant)
    tick_s = np.empty(ticks)
    eng.start()
    try:
        for i in range(ticks):
            t0 = time.perf_counter()
            eng.tick()
            tick_s[i] = time.perf_counter() - t0
    finally:
        eng.stop()
    d = plant.diagnostics()
    us = tick_s * 1e6
    return {
        "ticks": ticks,
        "rtt_ms": d["rtt"],
        "tick_us": {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "max": float(us.max())},
        "fault": eng.safety.fault_detail if eng.safety.fault else None,
        "rejected": d["rejected"],
        "lost_frames": d["counters"]["lost_frames"],
    }


def bench_virtual(ticks: int = 5000) -> dict:
    from backend.can_rig import CanPlant
    from sim.pilots import make_pilot
    from sim.plant import SimPlant
    from sim.rig_emulator import RigEmulator

    channel = f"bench-{uuid.uuid4().hex[:8]}"
    emu = RigEmulator(SimPlant(make_pilot("sine")), channel=channel).start()
    try:
        return _trial(CanPlant(channel=channel, rx_wait=0.1), ticks)
    finally:
        emu.stop()


def bench_loopback(ticks: int = 5000, timeout: float = 20.0) -> dict:
    """The emulator as its own process (``mipexo rig-emulator --port 0``), reached over python-can-remote on 127.0.0.1."""
    from backend.can_rig import CanPlant

    proc = subprocess.Popen(
        [sys.executable, "-m", "console.cli", "rig-emulator", "--transport", "remote", "--host", "127.0.0.1", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        url = None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            m = re.search(r"(ws://127\.0\.0\.1:\d+/)", line)
            if m:
                url = m.group(1)
                break
        if url is None:
            raise RuntimeError("mipexo rig-emulator did not report its address")
        out = _trial(CanPlant(interface="remote", channel=url, rx_wait=0.1), ticks)
        out["transport"] = f"python-can-remote {url} (separate process)"
        return out
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()


def run_can(args: argparse.Namespace) -> dict:
    """Both transports; prints a summary and returns the figures (the caller writes ``--json``)."""
    ticks = int(getattr(args, "can_ticks", 5000) or 5000)
    res: dict = {"goal_p99_ms": GOAL_P99_MS}
    res["virtual"] = v = bench_virtual(ticks)
    try:
        res["loopback"] = bench_loopback(ticks)
    except Exception as exc:  # the loopback transport is reported, not required
        res["loopback"] = {"error": f"{type(exc).__name__}: {exc}"}
    res["virtual_meets_goal"] = bool(v["rtt_ms"]["p99_ms"] <= GOAL_P99_MS)
    for name in ("virtual", "loopback"):
        r = res[name]
        if "error" in r:
            print(f"CAN round trip, {name}: unavailable ({r['error']})")
            continue
        rt = r["rtt_ms"]
        goal = f"  [goal p99 <= {GOAL_P99_MS:g} ms]" if name == "virtual" else "  [reported]"
        print(
            f"CAN round trip, {name}: p50 {rt['p50_ms']:.3f} ms  p99 {rt['p99_ms']:.3f} ms  max {rt['max_ms']:.2f} ms"
            f"  (n={rt['n']}; tick median {r['tick_us']['median']:.0f} us; fault {r['fault']}){goal}"
        )
    return res


if __name__ == "__main__":  # pragma: no cover
    print(run_can(argparse.Namespace(json=None)))

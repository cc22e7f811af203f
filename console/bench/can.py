"""``mipexo bench --can``: tick -> TorqueCommand -> emulator -> JointState round trip.

Two transports, the same closed-loop MIP trial (lockstep engine, command-clocked
emulator): python-can ``virtual`` with the emulator in this process (goal:
p99 <= 1 ms), and the loopback transport -- ``mipexo rig-emulator`` as its own
process behind python-can-remote on 127.0.0.1.  The round trip is what
CanPlant measures itself: from ``bus.send`` of a TorqueCommand to the decode of
the JointState closing the rig cycle that answers it (PilotState.CmdEcho).

``python -m console.bench.can --live 30`` is the live check: the engine
process's loop (SCHED_FIFO, 50 us switch interval, absolute 1 kHz deadlines,
learning in a worker thread) against ``mipexo rig-emulator`` in its own
process over python-can-remote, with the default watchdog; it counts the
watchdog trips and the distribution of gaps (consecutive periods without a new
valid JointState).  ``--baseline`` runs both sides as they were before
(the emulator behind the virtual-channel bridge, SCHED_OTHER, Python's 5 ms
switch interval; no gc.freeze on either side).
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


def _matched(preset_name: str) -> dict:
    """Engine options and the CanPlant's ``expect_leg`` for a leg preset, as the console builds them."""
    from backend.control import AccelParams
    from console.live.spec import ACCEL_CUTOFF_HZ
    from sim.rig_emulator import leg_identity
    from sim.rig_like import preset

    leg, sensors = preset(preset_name)
    return {"leg": leg, "sensors": sensors, "accel": AccelParams(source="measured", cutoff_hz=ACCEL_CUTOFF_HZ), "expect": leg_identity(leg, sensors, preset=preset_name)}


def _trial(plant, ticks: int) -> dict:
    from sim.scenarios import build_engine

    eng = build_engine(controller="mip", pilot="sine", plant=plant)  # the paper's bar: the emulator's default leg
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
    m = _matched("paper")
    emu = RigEmulator(SimPlant(make_pilot("sine")), channel=channel).start()
    try:
        return _trial(CanPlant(channel=channel, rx_wait=0.1, expect_leg=m["expect"]), ticks)
    finally:
        emu.stop()


def _spawn_emulator(extra: tuple[str, ...] = (), timeout: float = 20.0) -> tuple[subprocess.Popen, str, str]:
    """``mipexo rig-emulator --port 0`` as its own process; returns (process, url, its ready line)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "console.cli", "rig-emulator", "--transport", "remote", "--host", "127.0.0.1", "--port", "0", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        m = re.search(r"(ws://127\.0\.0\.1:\d+/)", line)
        if m:
            return proc, m.group(1), line.strip()
    _end(proc)
    raise RuntimeError("mipexo rig-emulator did not report its address")


def _end(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()


def bench_loopback(ticks: int = 5000, timeout: float = 20.0) -> dict:
    """The emulator as its own process (``mipexo rig-emulator --port 0``), reached over python-can-remote on 127.0.0.1."""
    from backend.can_rig import CanPlant

    proc, url, _ = _spawn_emulator(("--preset", "paper"), timeout=timeout)
    try:
        out = _trial(CanPlant(interface="remote", channel=url, rx_wait=0.1, expect_leg=_matched("paper")["expect"]), ticks)
        out["transport"] = f"python-can-remote {url} (separate process)"
        return out
    finally:
        _end(proc)


BASELINE_EMULATOR_ARGS = ("--transport", "remote-bridge", "--rt-priority", "0", "--no-gc-freeze", "--switch-interval", "0")
"""The emulator as it was before: behind the virtual-channel bridge, SCHED_OTHER, Python's 5 ms switch interval, no gc.freeze."""

GAP_BINS = ((1, 1), (2, 2), (3, 3), (4, 4), (5, 9), (10, 19), (20, 10**9))


def _runs(missed) -> list[int]:
    """Lengths of the runs of consecutive periods without a new valid JointState (from per-tick ``missed_periods``)."""
    runs = []
    prev = 0
    for m in missed:
        if m == 0 and prev > 0:
            runs.append(prev)
        prev = m
    if prev > 0:
        runs.append(prev)
    return runs


def gap_histogram(missed) -> tuple[dict[str, int], int]:
    """Runs of consecutive periods without a new valid JointState, from the per-tick ``missed_periods``: (counts by bin, longest)."""
    runs = _runs(missed)
    hist = {(f"{lo}" if lo == hi else (f"{lo}-{hi}" if hi < 10**9 else f">={lo}")): sum(1 for r in runs if lo <= r <= hi) for lo, hi in GAP_BINS}
    return hist, max(runs, default=0)


def _cpu_times() -> tuple[float, float]:
    """(total, steal) jiffies from /proc/stat (zeros where there is none)."""
    try:
        with open("/proc/stat") as f:
            v = [float(x) for x in f.readline().split()[1:]]
        return sum(v), (v[7] if len(v) > 7 else 0.0)
    except (OSError, ValueError):
        return 0.0, 0.0


def _direct_saturation(preset_name: str, n: int) -> dict:
    """The same trial on the direct SimPlant (lockstep): the plant's own saturation, for comparison."""
    from sim.scenarios import build_engine

    m = _matched(preset_name)
    eng = build_engine(controller="mip", pilot="sine", leg=m["leg"], sensors=m["sensors"], accel=m["accel"])
    eng.start()
    eng.run_lockstep(n)
    eng.stop()
    return {"actuator": int(eng.plant.saturated_ticks), "safety": int(eng.safety.saturated_ticks), "fault": eng.safety.fault}


def saturation_lockstep(seconds: float = 60.0, *, preset: str = "rig_like", emulator_preset: str | None = None) -> dict:
    """A lockstep trial over CAN (``virtual``, command-clocked emulator) against the same trial on the direct SimPlant.

    Saturated ticks of the actuator (the emulator's SimPlant) and of Safety
    (``torque_max``) on both, and the fault if any.  ``emulator_preset``
    other than ``preset`` reproduces the mismatch of the issue (the session
    check is left out for it: ``expect_leg=None``).
    """
    from backend.can_rig import CanPlant
    from sim.pilots import make_pilot
    from sim.plant import SimPlant
    from sim.rig_emulator import RigEmulator
    from sim.rig_like import preset as leg_preset
    from sim.scenarios import build_engine

    m = _matched(preset)
    emu_leg, emu_sensors = leg_preset(emulator_preset or preset)
    n = int(round(seconds * 1000.0))
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    emu = RigEmulator(SimPlant(make_pilot("sine"), emu_leg, emu_sensors), channel=channel).start()
    try:
        plant = CanPlant(channel=channel, rx_wait=0.1, expect_leg=m["expect"] if emulator_preset in (None, preset) else None)
        eng = build_engine(controller="mip", pilot="sine", plant=plant, leg=m["leg"], accel=m["accel"])
        eng.start()
        eng.run_lockstep(n)
        eng.stop()
        over_can = {"actuator": int(emu.plant.saturated_ticks), "safety": int(eng.safety.saturated_ticks), "fault": eng.safety.fault_detail or None}
    finally:
        emu.stop()
    return {"seconds": seconds, "controller_leg": preset, "emulator_leg": emulator_preset or preset, "ticks": n, "over_can": over_can, "direct": _direct_saturation(preset, n)}


def live_loopback(seconds: float = 30.0, *, emulator_args: tuple[str, ...] = (), plant_options: dict | None = None, rt_priority: int = 50, switch_interval: float = 5e-5, learn_fifo: bool = True, preset: str = "rig_like") -> dict:
    """The console engine's loop against the loopback emulator for ``seconds``; counts watchdog trips and gaps.

    The calling thread runs the loop the way ``console/engine_proc.py`` does
    (SCHED_FIFO ``rt_priority`` where permitted, ``sys.setswitchinterval``,
    RealtimeClock at 1 kHz, per-cycle learning in a worker thread); both are
    put back afterwards.  Run it from a process of its own
    (``python -m console.bench.can --live``), not from a test.  The plant has
    the default CanConfig (watchdog 5 periods) unless ``plant_options`` says
    otherwise; every CanFault the plant raises is counted (the engine latches
    the first, then the plant raises once per episode, and the host's Fault
    heartbeat latches the rig too: ``gaps_over_watchdog`` counts every gap
    that would trip on its own).  The emulator runs
    leg ``preset`` and the controller models the same leg (the session
    refuses another), as the console does; the saturated ticks of the
    emulator's actuator and of Safety are reported beside those of the same
    trial on the direct SimPlant.  ``learn_fifo=False``
    puts the learning worker back to SCHED_OTHER (the engine process's worker
    inherits SCHED_FIFO from the control thread).
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    from backend.can_rig import CanFault, CanPlant
    from backend.realtime import RealtimeClock, try_realtime
    from sim.scenarios import build_engine

    proc, url, ready = _spawn_emulator(("--preset", preset, *emulator_args))
    m = _matched(preset)
    old_switch = sys.getswitchinterval()
    old_sched = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    old_param = os.sched_getparam(0) if old_sched is not None else None
    pool = None
    try:
        rt = try_realtime(rt_priority) if rt_priority > 0 else None
        sys.setswitchinterval(switch_interval)
        init = None if learn_fifo else (lambda: os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0)))
        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="learn", initializer=init)
        plant = CanPlant(interface="remote", channel=url, expect_leg=m["expect"], **(plant_options or {}))
        trips: dict[str, int] = {}
        first_trip: list[float] = []
        read = plant.read

        def counting_read(t: float, dt: float):
            try:
                return read(t, dt)
            except CanFault as exc:
                trips[exc.name] = trips.get(exc.name, 0) + 1
                if not first_trip:
                    first_trip.append(t)
                raise

        plant.read = counting_read  # type: ignore[method-assign]
        eng = build_engine(controller="mip", pilot="sine", plant=plant, leg=m["leg"], accel=m["accel"], learn_async=pool.submit)
        n = int(round(seconds * 1000.0))
        missed = np.zeros(n, dtype=np.int32)
        clock = RealtimeClock(1000.0)
        load0, cpu0 = os.getloadavg()[0], _cpu_times()
        eng.start()
        clock.start()
        try:
            for i in range(n):
                clock.wait()
                eng.tick()
                missed[i] = plant.missed_periods
                clock.done()
        finally:
            eng.stop()
        cpu1 = _cpu_times()
        proc.terminate()
        tail = proc.communicate(timeout=10)[0]
        sat = re.search(r"saturated (\d+)", tail or "")
        hist, longest = gap_histogram(missed)
        d = plant.diagnostics()
        return {
            "seconds": seconds,
            "ticks": n,
            "emulator": ready,
            "host": (f"{rt.policy} {rt.priority}" if rt is not None else "SCHED_OTHER") + ("" if learn_fifo else ", learning worker SCHED_OTHER"),
            "watchdog_periods": plant.config.watchdog_periods,
            "trips": sum(trips.values()),
            "gaps_over_watchdog": sum(1 for _ in _runs(missed) if _ >= plant.config.watchdog_periods),
            "trips_by_kind": trips,
            "first_trip_s": first_trip[0] if first_trip else None,
            "gaps": hist,
            "longest_gap": longest,
            "preset": preset,
            "saturated": {"actuator": int(sat.group(1)) if sat else None, "safety": int(eng.safety.saturated_ticks)},
            "saturated_direct": _direct_saturation(preset, n),
            "fault": eng.safety.fault_detail if eng.safety.fault else None,
            "rtt_ms": d["rtt"],
            "rejected": {k: v for k, v in d["counters"].items() if v and k not in ("rx_frames", "valid", "tx_frames", "unknown_id")},
            "overruns": clock.overruns,
            "skipped": clock.skipped,
            "exceptions": eng.exceptions,
            "load_before": load0,
            "load_after": os.getloadavg()[0],
            "steal_pct": 100.0 * (cpu1[1] - cpu0[1]) / (cpu1[0] - cpu0[0]) if cpu1[0] > cpu0[0] else 0.0,
        }
    finally:
        sys.setswitchinterval(old_switch)
        if old_sched is not None:
            try:
                os.sched_setscheduler(0, old_sched, old_param)
            except OSError:
                pass
        if pool is not None:
            pool.shutdown(wait=False)
        _end(proc)


def format_live(r: dict) -> str:
    rt = r["rtt_ms"]
    gaps = "  ".join(f"{k}:{v}" for k, v in r["gaps"].items())
    return (
        f"live over python-can-remote, {r['seconds']:g} s at 1 kHz, watchdog {r['watchdog_periods']} periods\n"
        f"  emulator: {r['emulator']}\n  host: {r['host']}\n"
        f"  watchdog trips {r['trips']} {r['trips_by_kind']} (first at t = {r['first_trip_s']}); gaps of {r['watchdog_periods']}+ periods {r['gaps_over_watchdog']} (each would trip the watchdog; after the first the fault is latched on both sides)\n"
        f"  gaps (periods: count) {gaps}  longest {r['longest_gap']}\n"
        f"  round trip p50 {rt['p50_ms']:.3f} ms  p99 {rt['p99_ms']:.3f} ms  max {rt['max_ms']:.2f} ms (n={rt['n']})\n"
        f"  leg {r['preset']}: saturated ticks actuator {r['saturated']['actuator']}, safety {r['saturated']['safety']} (direct SimPlant, same trial: actuator {r['saturated_direct']['actuator']}, safety {r['saturated_direct']['safety']}); fault {r['fault']}\n"
        f"  rejected {r['rejected']}  overruns {r['overruns']}  skipped {r['skipped']}  exceptions {r['exceptions']}\n"
        f"  machine: load average {r['load_before']:.2f} before, {r['load_after']:.2f} after; CPU steal {r['steal_pct']:.1f} %"
    )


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


def main(argv: list[str] | None = None) -> int:  # pragma: no cover - a measurement, run by hand
    import json

    p = argparse.ArgumentParser(prog="python -m console.bench.can", description=__doc__.split("\n\n")[0])
    p.add_argument("--live", type=float, default=0.0, metavar="SECONDS", help="the live loopback check for this many seconds (default: the round-trip bench)")
    p.add_argument("--baseline", action="store_true", help="--live with both sides untuned (emulator SCHED_OTHER, 5 ms switch interval, no gc.freeze)")
    p.add_argument("--emulator-arg", action="append", default=[], metavar="ARG", help="extra rig-emulator argument (repeatable)")
    p.add_argument("--plant-arg", action="append", default=[], metavar="KEY=VALUE", help="CanPlant option (JSON value), e.g. watchdog_periods=5")
    p.add_argument("--learn-other", action="store_true", help="--live with the learning worker at SCHED_OTHER instead of the control thread's SCHED_FIFO")
    p.add_argument("--saturation", type=float, default=0.0, metavar="SECONDS", help="saturated ticks of a lockstep trial over CAN (virtual) on the matched leg and on the mismatched one, beside the direct SimPlant")
    p.add_argument("--json", default=None, help="also write the figures here")
    a = p.parse_args(argv)
    if a.saturation:
        res = {"matched": saturation_lockstep(a.saturation), "mismatched": saturation_lockstep(a.saturation, emulator_preset="paper")}
        for k, r in res.items():
            print(f"{k}: controller {r['controller_leg']}, emulator {r['emulator_leg']}, {r['ticks']} ticks: over CAN actuator {r['over_can']['actuator']} / safety {r['over_can']['safety']} saturated (fault {r['over_can']['fault']}); direct actuator {r['direct']['actuator']} / safety {r['direct']['safety']}")
    elif not a.live:
        res = run_can(argparse.Namespace(json=None))
    else:
        opts = {}
        for kv in a.plant_arg:
            k, _, v = kv.partition("=")
            try:
                opts[k] = json.loads(v)
            except ValueError:
                opts[k] = v
        emu = tuple(a.emulator_arg)
        if a.baseline:
            emu = BASELINE_EMULATOR_ARGS + emu
            opts.setdefault("gc_freeze", False)
        res = live_loopback(a.live, emulator_args=emu, plant_options=opts, learn_fifo=not a.learn_other)
        print(format_live(res))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1, default=str)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""``mipexo rig-emulator``: the simulated leg and pilot behind the mipexo CAN protocol, as its own process.

Default transport: a python-can-remote server on 127.0.0.1 whose one client
is served by the emulator itself (no ``virtual`` channel in between: one
thread reads the host's frames, steps the leg and writes the answering cycle
in one write), so a host connects with::

    mipexo serve --plant can --can-interface remote --can-channel ws://127.0.0.1:54701/

``--transport remote-bridge`` is the python-can-remote server bridging an
in-process ``virtual`` channel (several clients may listen; two more thread
hand-offs per cycle).  ``--transport bus`` puts the emulator straight on a python-can bus instead
(``--interface socketcan --channel vcan0`` where the kernel has vcan).
Faults are scheduled with ``--fault KIND[@START][+DURATION]`` (seconds of
emulator time; kinds: drop, delay, corrupt, freeze, silent, garbage).
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
import time

_FAULT = re.compile(r"^(?P<kind>[a-z]+)(?:@(?P<start>[0-9.]+))?(?:\+(?P<dur>[0-9.]+))?$")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--transport", choices=("remote", "remote-bridge", "bus"), default="remote", help="remote: python-can-remote server on a loopback address, the emulator serving its client directly (default); remote-bridge: the same server bridging a virtual channel (several clients); bus: straight on --interface/--channel")
    p.add_argument("--host", default="127.0.0.1", help="remote: loopback address to listen on (default 127.0.0.1; non-loopback addresses are refused)")
    p.add_argument("--port", type=int, default=54701, help="remote: TCP port (default 54701; 0 picks a free one, printed on stdout)")
    p.add_argument("--interface", default="virtual", help="bus: python-can interface (default virtual)")
    p.add_argument("--channel", default="mipexo-rig", help="bus channel (remote-bridge: the virtual channel served)")
    p.add_argument("--bitrate", type=int, default=1_000_000, help="bus: bit rate (default 1000000)")
    p.add_argument("--clock", choices=("command", "wall"), default="command", help="command: one step per TorqueCommand (default); wall: free-running 1/dt")
    p.add_argument("--pilot", choices=("sine", "multi"), default="sine", help="pilot trajectory (default sine)")
    p.add_argument("--dt", type=float, default=1e-3, help="simulation step, s (default 0.001)")
    p.add_argument("--fault", action="append", default=[], metavar="KIND[@START][+DURATION]", help="schedule a fault (repeatable), e.g. silent@5+0.5, garbage@2")
    p.add_argument("--duration", type=float, default=0.0, help="exit after this many seconds of wall time (default: until Ctrl-C)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N", help="SCHED_FIFO priority for the emulator process (default 40, below the engine's 50; 0: stay SCHED_OTHER); refused without the privilege")
    p.add_argument("--gc-freeze", action=argparse.BooleanOptionalAction, default=True, help="gc.freeze() after start-up so a full garbage collection cannot stall a cycle (default on)")
    p.add_argument("--switch-interval", type=float, default=5e-5, metavar="S", help="sys.setswitchinterval for the emulator's threads (default 5e-05 s; 0: leave Python's 5 ms)")
    p.add_argument("--stats-every", type=float, default=0.0, help="print the emulator's counters every this many seconds (0: off)")


def _parse_fault(text: str, dt: float) -> dict:
    from backend.params import ParameterError
    from sim.rig_emulator import FAULTS

    m = _FAULT.match(text)
    if m is None or m["kind"] not in FAULTS:
        raise ParameterError("--fault", text, "KIND[@START][+DURATION] with KIND one of " + ", ".join(FAULTS))
    start = float(m["start"]) if m["start"] else 0.0
    out = {"kind": m["kind"], "at_step": max(1, round(start / dt))}
    if m["dur"]:
        out["duration"] = max(1, round(float(m["dur"]) / dt))
    return out


def run(args: argparse.Namespace) -> int:
    from backend.params import ParameterError
    from sim.pilots import make_pilot
    from sim.plant import SimPlant
    from sim.rig_emulator import DEFAULT_RT_PRIORITY, RemoteBridge, RemoteRigServer, RigEmulator, freeze_gc, tune_process

    prio = DEFAULT_RT_PRIORITY if args.rt_priority is None else args.rt_priority
    if not (0 <= prio <= 99) or args.switch_interval < 0:
        print("mipexo rig-emulator: --rt-priority must be in [0, 99], --switch-interval >= 0", file=sys.stderr)
        return 2
    # first, before any thread exists: the bridge's accept thread and the per-client threads it
    # starts, and the emulator's reader, all inherit the scheduling (Linux keeps it per thread)
    tuned = tune_process(prio, switch_interval=args.switch_interval or None)
    try:
        faults = [_parse_fault(f, args.dt) for f in args.fault]
        plant = SimPlant(make_pilot(args.pilot), dt=args.dt)
        bridge = None
        if args.transport == "remote":
            emu = RigEmulator(plant, interface=None, clock=args.clock, dt=args.dt)
            bridge = RemoteRigServer(emu, args.host, args.port)
            where = f"{bridge.url} (python-can-remote, served by the emulator)"
        elif args.transport == "remote-bridge":
            bridge = RemoteBridge(args.host, args.port, channel=args.channel)
            emu = RigEmulator(plant, interface="virtual", channel=args.channel, clock=args.clock, dt=args.dt)
            where = f"{bridge.url} (python-can-remote over virtual:{args.channel})"
        else:
            emu = RigEmulator(plant, interface=args.interface, channel=args.channel, clock=args.clock, dt=args.dt, bus_kwargs={"bitrate": args.bitrate})
            where = f"{args.interface}:{args.channel}"
    except (ParameterError, OSError) as exc:
        print(f"mipexo rig-emulator: {exc}", file=sys.stderr)
        return 2
    for f in faults:
        emu.inject(f.pop("kind"), **f)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if args.gc_freeze:
        tuned += ", " + freeze_gc()
    emu.start()
    print(f"rig emulator ready on {where}; clock {args.clock}, pilot {args.pilot}; {tuned}", flush=True)
    t0 = time.monotonic()
    last = t0
    try:
        while not stop.is_set():
            stop.wait(0.1)
            now = time.monotonic()
            if args.duration and now - t0 >= args.duration:
                break
            if args.stats_every and now - last >= args.stats_every:
                last = now
                print(f"step {emu.step}  faults {emu.active_faults()}  {emu.counters}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
        if bridge is not None:
            bridge.close()
    print(f"rig emulator stopped after {emu.step} steps: {emu.counters}", flush=True)
    return 0

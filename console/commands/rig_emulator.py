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
    p.add_argument("--preset", choices=("rig_like", "paper"), default="rig_like", help="the simulated leg (default rig_like, the console's default): the session reports it, and a console whose controller models another leg refuses the rig")
    p.add_argument("--pairing-key-file", default=None, metavar="PATH", help="pre-shared CAN pairing key (64 hex digits; default $MIPEXO_CAN_PAIRING_KEY_FILE or ~/.config/mipexo/can-pairing.key, created if missing); the console must use the same")
    p.add_argument("--rig-id", default="emulator", help="the rig's name in the session (at most 8 ASCII characters)")
    p.add_argument("--host-timeout", type=float, default=0.1, metavar="S", help="command clock: no authenticated host frame for S seconds while the drive is enabled latches the drive off until the host's authenticated reset (default 0.1; 0: off)")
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
    from backend.can_rig import key_id, load_pairing_key
    from sim.pilots import make_pilot
    from sim.plant import SimPlant
    from sim.rig_like import preset as leg_preset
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
        leg, sensors = leg_preset(args.preset)
        plant = SimPlant(make_pilot(args.pilot), leg=leg, sensors=sensors, dt=args.dt)
        key = load_pairing_key(args.pairing_key_file)
        session = dict(pairing_key=key, rig_id=args.rig_id, host_timeout_s=args.host_timeout)
        bridge = None
        if args.transport == "remote":
            emu = RigEmulator(plant, interface=None, clock=args.clock, dt=args.dt, **session)
            bridge = RemoteRigServer(emu, args.host, args.port)
            where = f"{bridge.url} (python-can-remote, served by the emulator)"
        elif args.transport == "remote-bridge":
            bridge = RemoteBridge(args.host, args.port, channel=args.channel)
            emu = RigEmulator(plant, interface="virtual", channel=args.channel, clock=args.clock, dt=args.dt, **session)
            where = f"{bridge.url} (python-can-remote over virtual:{args.channel})"
        else:
            emu = RigEmulator(plant, interface=args.interface, channel=args.channel, clock=args.clock, dt=args.dt, bus_kwargs={"bitrate": args.bitrate, "fd": True}, **session)
            where = f"{args.interface}:{args.channel}"
    except (ParameterError, OSError, ValueError) as exc:
        print(f"mipexo rig-emulator: {exc}", file=sys.stderr)
        return 2
    for f in faults:
        emu.inject(f.pop("kind"), **f)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if args.gc_freeze:
        tuned += ", " + freeze_gc()
    emu.start()
    print(f"rig emulator ready on {where}; clock {args.clock}, pilot {args.pilot}, {emu.identity.describe()}, rig id {emu.rig_id!r}, pairing key {key_id(key)}; {tuned}", flush=True)
    t0 = time.monotonic()
    last = t0
    try:
        while not stop.is_set():
            stop.wait(0.1)
            while emu.events:  # refused hosts, latches: the operator sees them
                print(f"rig emulator: {emu.events.popleft()}", flush=True)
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
    print(f"rig emulator stopped after {emu.step} steps, actuator saturated {plant.saturated_ticks} of them: {emu.counters}", flush=True)
    return 0

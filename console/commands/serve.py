"""``mipexo serve``: the engine process, the viser view and the HTTP API, on 127.0.0.1 by default."""

from __future__ import annotations

import argparse
import json
import sys

from sim.legs import LEG_NAMES

__all__ = ["add_arguments", "run", "parse_plant_args"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", default="sim", help="plant registry name (default: sim, the simulated leg)")
    p.add_argument("--preset", default="rig_like", choices=("rig_like", "paper"), help="simulated leg: rig_like (human-scale, sensor effects) or paper (light bar, ideal sensors)")
    p.add_argument("--leg", default="1dof", choices=LEG_NAMES, help="leg of the trials: 1dof (the knee), two-link (the HUALEX hip + knee leg walking with the gait pilot) or bilateral (both legs' hip and knee); the walking legs are simulated only; a trial may ask for another (default: 1dof)")
    p.add_argument("--pilot-file", default=None, metavar="PATH", help="1-DOF leg, simulated plant: play this CSV pilot (t,theta_h[,heel_strike]; docs/ROBUSTNESS.md) as pilot `file`, the default pilot then; a trial faults (zero torque) when the file ends")
    p.add_argument("--plant-arg", action="append", default=[], metavar="KEY=VALUE", help="extra plant constructor argument (repeatable; VALUE parsed as JSON when it can be)")
    p.add_argument("--can-interface", default=None, help="with --plant can: python-can interface (e.g. remote, socketcan, virtual)")
    p.add_argument("--can-channel", default=None, help="with --plant can: python-can channel (e.g. ws://127.0.0.1:54701/, can0)")
    p.add_argument("--can-bitrate", type=int, default=None, help="with --plant can: bitrate (default: the plant's, 1 Mbit/s)")
    p.add_argument("--can-pairing-key-file", default=None, metavar="PATH", help="with --plant can: the pre-shared pairing key the rig (or mipexo rig-emulator --pairing-key-file) holds (default $MIPEXO_CAN_PAIRING_KEY_FILE or ~/.config/mipexo/can-pairing.key)")
    p.add_argument("--api-port", type=int, default=8000, help="HTTP API port (default 8000)")
    p.add_argument("--viser-port", type=int, default=8080, help="viser view port (default 8080)")
    p.add_argument("--host", default="127.0.0.1", help="bind address of the API and the view (default 127.0.0.1)")
    p.add_argument("--recordings", default="recordings", metavar="DIR", help="directory of the trial .rrd files (default ./recordings)")
    p.add_argument("--rate", type=float, default=1000.0, help="control rate in Hz, 200-2000 (default 1000)")
    p.add_argument("--catalog", default=None, metavar="PATH", help="trial catalogue (SQLite; default: catalog.sqlite in the recordings folder)")
    p.add_argument("--no-record", action="store_true", help="start with recording off")
    p.add_argument("--heartbeat-timeout", type=float, default=0.5, help="engine goes safe after this many seconds without the console (default 0.5)")


def parse_plant_args(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--plant-arg {item!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from backend.params import ParameterError

    from console.catalog import attach as attach_catalog
    from console.live.runtime import Runtime
    from console.web.api import create_app
    from console.web.view import ConsoleView

    plant_kwargs = dict(getattr(args, "plant_kwargs", None) or {})  # a plant helper may fill this
    for flag, key in (("can_interface", "interface"), ("can_channel", "channel"), ("can_bitrate", "bitrate"), ("can_pairing_key_file", "pairing_key")):
        value = getattr(args, flag, None)
        if value is not None:
            if args.plant != "can":
                print(f"mipexo serve: --{flag.replace('_', '-')} needs --plant can", file=sys.stderr)
                return 2
            plant_kwargs[key] = value
    plant_kwargs.update(parse_plant_args(args.plant_arg))
    try:
        rt = Runtime(
            plant=args.plant,
            plant_kwargs=plant_kwargs,
            rate=args.rate,
            recordings=args.recordings,
            preset=args.preset,
            leg=getattr(args, "leg", "1dof"),
            record=not args.no_record,
            heartbeat_timeout=args.heartbeat_timeout,
            pilot_file=args.pilot_file,
        )
    except ParameterError as exc:
        print(f"mipexo serve: {exc}", file=sys.stderr)
        return 2
    rt.start()
    view = catalog = None
    try:
        catalog = attach_catalog(rt, path=args.catalog)  # files every trial (docs/CATALOG.md)
        view = ConsoleView(rt, host=args.host, port=args.viser_port, catalog=catalog).start()
        app = create_app(rt)
        app.state.catalog = catalog
        config = uvicorn.Config(app, host=args.host, port=args.api_port, log_level="warning", lifespan="on")
        server = uvicorn.Server(config)
        info = rt.engine_info
        print("mipexo console", flush=True)
        print(f"  view (viser):   {view.url}", flush=True)
        print(f"  API:            http://{args.host}:{args.api_port}/api/status", flush=True)
        print(f"  API docs:       http://{args.host}:{args.api_port}/docs", flush=True)
        print(f"  telemetry (WS): ws://{args.host}:{args.api_port}/api/telemetry", flush=True)
        print(f"  recordings:     {rt.recordings.resolve()}", flush=True)
        print(f"  trials:         http://{args.host}:{args.api_port}/trials   catalogue {catalog.status()['path'] or 'UNAVAILABLE: ' + str(catalog.error)}", flush=True)
        print(f"  engine:         pid {info.get('pid')}, {args.rate:g} Hz, {info.get('rt')} ({info.get('rt_detail')}), plant {args.plant}" + (f" ({args.preset})" if args.plant == "sim" else "") + f", {rt.leg} leg", flush=True)
        print(f"  shared memory:  {rt.ring.name} {rt.status_block.name}", flush=True)
        print("Ctrl-C stops.", flush=True)
        server.run()
    finally:
        if view is not None:
            view.close()
        rt.close()
        if catalog is not None:
            catalog.close()
    return 0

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
    p.add_argument("--auth-file", default=None, metavar="PATH", help="TOML file with [tokens] operator = \"...\" (and observer = \"...\"); default: new tokens, printed once in the view URL")
    p.add_argument("--no-auth", action="store_true", help="no tokens (loopback only): every local program, and every web page that passes the Origin check, may then move the leg")
    p.add_argument("--insecure", action="store_true", help="allow --host beyond loopback without TLS (tokens travel in clear)")
    p.add_argument("--tls-cert", default=None, metavar="PEM", help="serve the API and the view over TLS with this certificate (with --tls-key)")
    p.add_argument("--tls-key", default=None, metavar="PEM", help="private key of --tls-cert")
    p.add_argument("--allow-origin", action="append", default=[], metavar="URL", help="another origin (scheme://host[:port]) that may use the console, e.g. a reverse proxy's; opens CORS to it (repeatable)")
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

    from backend.telemetry import CommandError
    from console.catalog import attach as attach_catalog
    from console.commands.preflight import PreflightError, check_all
    from console.live.runtime import Runtime
    from console.security import Role, Security, SecurityError, ViserGateError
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
    try:  # every check before any URL is printed
        sec = Security.create(
            host=args.host,
            ports=(args.api_port,),
            auth_file=args.auth_file,
            no_auth=args.no_auth,
            insecure=args.insecure,
            tls_cert=args.tls_cert,
            tls_key=args.tls_key,
            allow_origins=tuple(args.allow_origin),
        )
        check_all(args, plant_kwargs)
    except (SecurityError, PreflightError) as exc:
        print(f"mipexo serve: {exc}", file=sys.stderr)
        return 2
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
    try:
        rt.start()
    except CommandError as exc:
        print(f"mipexo serve: the engine process did not start ({exc}); check --plant and its arguments", file=sys.stderr)
        return 2
    view = catalog = None
    try:
        catalog = attach_catalog(rt, path=args.catalog)  # files every trial (docs/CATALOG.md)
        try:
            view = ConsoleView(rt, host=args.host, port=args.viser_port, catalog=catalog, security=sec).start()
        except ViserGateError as exc:
            print(f"mipexo serve: {exc}", file=sys.stderr)
            return 2
        app = create_app(rt, security=sec)
        app.state.catalog = catalog
        tls = {"ssl_certfile": args.tls_cert, "ssl_keyfile": args.tls_key} if args.tls_cert else {}
        config = uvicorn.Config(app, host=args.host, port=args.api_port, log_level="warning", lifespan="on", **tls)
        server = uvicorn.Server(config)
        info = rt.engine_info
        api = f"{sec.scheme}://{args.host}:{args.api_port}"
        print("mipexo console", flush=True)
        print(f"  view (viser):   {sec.url(view.url + '/')}", flush=True)
        if sec.tokens is not None and sec.tokens.observer:
            print(f"  observer view:  {sec.url(view.url + '/', Role.OBSERVER)}   (view, telemetry, recordings, E-stop)", flush=True)
        print(f"  API:            {api}/api/status   (Authorization: Bearer TOKEN, the token= of the view URL)", flush=True)
        print(f"  API docs:       {sec.url(api + '/docs')}", flush=True)
        print(f"  telemetry (WS): {'wss' if args.tls_cert else 'ws'}://{args.host}:{args.api_port}/api/telemetry", flush=True)
        if sec.tokens is None:
            print("  AUTHENTICATION OFF (--no-auth): every program on this machine, and every web page that passes the Origin check, can start trials, change gains and reset the e-stop.", flush=True)
        elif sec.tokens.source != "generated":
            print(f"  tokens:         from {sec.tokens.source}", flush=True)
        print(f"  recordings:     {rt.recordings.resolve()}", flush=True)
        print(f"  trials:         {api}/trials   catalogue {catalog.status()['path'] or 'UNAVAILABLE: ' + str(catalog.error)}", flush=True)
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

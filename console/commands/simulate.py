"""``mipexo simulate``: one offline trial -> CSV (one row per tick) + JSON sidecar (+ .rrd)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from backend.control import ACCEL_MODES, CONTROLLER_MODES, PREDICTOR_MODES
from backend.params import ParameterError
from backend.types import SAMPLE_FIELDS

CSV_COLUMNS = SAMPLE_FIELDS  # t,theta_h,dtheta_h,theta,dtheta,theta_hat,dtheta_hat,tau_h,tau_hat_h,tau_c,tau_cmd,...


def add_arguments(p: argparse.ArgumentParser) -> None:
    from sim.legs import LEG_NAMES

    p.add_argument("--leg", choices=LEG_NAMES, default="1dof", help="which leg of the registry (default: 1dof)")
    p.add_argument("--controller", choices=CONTROLLER_MODES, default="mip")
    p.add_argument("--pilot", default="sine", help="sine | multi | harmonics | chirp | knee | step (1dof; --set pilot.FIELD=VALUE), gait (two-link, bilateral)")
    p.add_argument("--pilot-file", metavar="PATH", help="1dof: the pilot from a CSV t,theta_h[,heel_strike] (sim/pilot_file.py)")
    p.add_argument("--preset", choices=("paper", "rig_like"), default="paper", help="1dof: simulated leg as serve's presets (default paper)")
    p.add_argument("--model-error", type=float, default=0.0, metavar="E", help="J_hat = (1-E) J, B_hat = (1-E) B; E in [0, 1)")
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="simulated seconds (default 10)")
    p.add_argument("--predictor", choices=PREDICTOR_MODES, default="robust", help="robust (default), ilc (anticipating DMP) or paper")
    p.add_argument("--accel", choices=ACCEL_MODES, default="measured", help="acceleration source of eq. 7 (default measured)")
    p.add_argument("--speed", type=float, default=1.0, metavar="V", help="walking legs: walking speed in m/s")
    from console.commands.two_link import add_two_link_arguments

    add_two_link_arguments(p)
    p.add_argument("--rate", type=float, default=1000.0, help="control rate in Hz (default 1000)")
    p.add_argument("--csv", required=True, metavar="PATH", help="per-tick CSV; PATH.json gets every parameter")
    p.add_argument("--rrd", metavar="PATH", help="also write a Rerun recording")
    p.add_argument("--warm-start", metavar="PATH", help="1dof, robust predictor: start from a state learned in an earlier trial (same pilot, leg, preset)")
    p.add_argument("--warm-start-out", metavar="PATH", help="1dof, robust predictor: write the learned state at the end of the trial")
    p.add_argument("--catalog", metavar="PATH", help="also file the run in this trial catalogue (origin simulate; docs/CATALOG.md)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override any parameter, e.g. leg.J=0.05 gains.alpha=50 sensors.velocity_noise=0.01 predictor.gate=false "
        "(sections: leg, sensors, gains, predictor, dmp, accel, limits); repeatable",
    )
    p.add_argument("--gains-file", metavar="PATH", help="start from the [gains] of a preset file (mipexo tune's best_gains.toml); --set still overrides")


def run(args: argparse.Namespace) -> int:
    if args.leg != "1dof":
        from console.commands.two_link import simulate_walking

        if getattr(args, "catalog", None):
            print(f"error: --catalog files 1-DOF runs only (the {args.leg} leg is not filed yet: docs/CATALOG.md)", file=sys.stderr)
            return 2
        return simulate_walking(args)
    from sim.scenarios import build_engine, metrics, run_trial

    if not (0.0 < args.duration <= 3600.0):
        print(f"error: --duration = {args.duration} is not allowed: must be in (0, 3600] s", file=sys.stderr)
        return 2
    if not (200.0 <= args.rate <= 2000.0):
        print(f"error: --rate = {args.rate} is not allowed: must be in [200, 2000] Hz", file=sys.stderr)
        return 2
    try:
        from backend.control import PredictorParams
        from sim.trial_presets import trial_setup

        base = {"predictor": PredictorParams(mode=args.predictor)}
        if args.gains_file:
            from backend.gains import Gains
            from console.study import load_gains_file

            base["gains"] = Gains(**load_gains_file(args.gains_file))
        o = trial_setup(preset_name=args.preset, pilot=args.pilot, pilot_file=args.pilot_file, items=args.set, duration=args.duration, accel_source=args.accel, base=base)
        engine = build_engine(
            controller=args.controller,
            predictor=o["predictor"],
            accel=o["accel"],
            pilot=o["pilot"],
            model_error=args.model_error,
            dt=1.0 / args.rate,
            leg=o.get("leg"),
            sensors=o.get("sensors"),
            gains=o.get("gains"),
            limits=o.get("limits"),
            dmp=o.get("dmp"),
        )
        meta = _warm_start(args, engine, o)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    log = run_trial(engine, args.duration, progress=_progress(args.duration, engine.dt))
    wall = time.perf_counter() - t0
    print(file=sys.stderr)
    csv = Path(args.csv)
    csv.parent.mkdir(parents=True, exist_ok=True)
    cols = log.columns()
    np.savetxt(csv, np.column_stack([cols[c] for c in CSV_COLUMNS]), delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.9g")
    m = metrics(log)
    sidecar = {
        "command": "simulate",
        "controller": args.controller,
        "preset": args.preset,
        "overrides": list(args.set),
        "warm_start": args.warm_start,
        "predictor": engine.predictor.params.to_dict(),
        "dmp": engine.predictor.dmp_params.to_dict() if hasattr(engine.predictor, "dmp_params") else None,
        "accel": engine.controller.accel_params.to_dict(),
        "model": engine.controller.model.to_dict(),
        "model_error": args.model_error,
        "gains": engine.store.current.to_dict(),
        "safety": engine.safety.limits.to_dict(),
        "plant": engine.plant.describe(),
        "duration": args.duration,
        "rate": args.rate,
        "ticks": log.n,
        "fault": engine.safety.fault,
        "wall_seconds": wall,
        "units": {"angle": "rad", "velocity": "rad/s", "torque": "N·m", "time": "s"},
        "columns": list(CSV_COLUMNS),
        "metrics": {k: v for k, v in m.items() if k != "cycles"},
        "cycles": m["cycles"],
    }
    if args.warm_start_out:
        from backend.control.robust import write_state_file

        write_state_file(args.warm_start_out, engine.predictor.to_state(meta))
        sidecar["warm_start_out"] = args.warm_start_out
    Path(str(csv) + ".json").write_text(json.dumps(sidecar, indent=2))
    if args.rrd:
        from console.recording.offline_rrd import write_rrd

        write_rrd(args.rrd, cols, sidecar)
    print(
        f"{args.controller} on {args.pilot}: rmse {m['rmse']:.3e} rad, steady {m['rmse_steady']:.3e} rad, "
        f"RMS tau_h {m['tau_h_rms']:.3e} N·m; {log.n} ticks in {wall:.2f} s -> {csv}"
        + (f", {args.rrd}" if args.rrd else "")
    )
    if getattr(args, "catalog", None):
        from console.catalog._offline import file_offline_trial

        files = {"rrd": args.rrd, "csv": csv, "json": str(csv) + ".json"}
        tid = file_offline_trial(args.catalog, origin="simulate", controller=args.controller, pilot=args.pilot, predictor=args.predictor, leg="1dof", rate=args.rate, ticks=log.n, gains=sidecar["gains"], metrics={**sidecar["metrics"], "cycles": m["cycles"]}, files=files, fault=engine.safety.fault, meta={"overrides": list(args.set), "model_error": args.model_error})
        print(f"filed as trial {tid} in {args.catalog}")
    if engine.safety.fault:
        print(f"warning: the trial ended in fault {engine.safety.fault}: {engine.safety.fault_detail}", file=sys.stderr)
        return 1
    return 0


def _warm_start(args: argparse.Namespace, engine, o: dict) -> dict | None:
    """Load ``--warm-start`` into the predictor (refusing a mismatched file); the meta a saved state names."""
    if not (args.warm_start or args.warm_start_out):
        return None
    from sim.leg import LegParams
    from sim.warm_start import trial_meta

    if not hasattr(engine.predictor, "to_state"):
        raise ParameterError("--predictor", engine.predictor.params.mode, "'robust' with --warm-start / --warm-start-out")
    meta = trial_meta(pilot=o["pilot"], leg=o.get("leg") or LegParams(), preset=args.preset)
    if args.warm_start:
        from backend.control.robust import read_state_file

        engine.predictor.from_state(read_state_file(args.warm_start), expect_meta=meta)
    return meta


def _progress(duration: float, dt: float):
    n = max(1, int(round(duration / dt)))

    def show(i: int) -> None:
        if sys.stderr.isatty():
            frac = i / n
            bar = "#" * int(30 * frac)
            print(f"\r[{bar:<30}] {100 * frac:5.1f} %", end="", file=sys.stderr)

    return show

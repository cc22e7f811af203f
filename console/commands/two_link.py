"""The walking legs behind ``mipexo simulate --leg {two-link,bilateral}`` and the HUALEX study of ``mipexo reproduce --hualex``.

``simulate_two_link(args)`` runs one walking trial and writes a per-tick CSV
(``t`` then, for each joint j in hip, knee: ``theta_h_j, theta_j, theta_hat_j,
tau_h_j`` and the other per-joint terms) with a JSON sidecar ``PATH.json``
holding every parameter.  ``reproduce_hualex(args)`` is the paper's Table 2 /
Fig. 11 study: per-joint tracking error and RMS interaction torque against
walking speed, SAC vs MIP, with the trend against speed.

Both read their options from an argparse Namespace with ``getattr`` defaults,
so the lead's subcommand parsers decide which options exist.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from backend.params import ParameterError

__all__ = ["simulate_walking", "simulate_two_link", "reproduce_hualex", "hualex_study", "hualex_report", "add_two_link_arguments", "CSV_LEAD", "CSV_PER_JOINT"]

CSV_LEAD = ("t",)
CSV_PER_JOINT = ("theta_h", "theta", "theta_hat", "tau_h", "dtheta_h", "dtheta", "dtheta_hat", "tau_hat_h", "tau_c", "tau_cmd", "authority")
CSV_TAIL = ("phi", "gait_event", "stance", "fault", "speed")
JOINT_NAMES = ("hip", "knee")
DEFAULT_MODEL_ERROR = 0.2
"""The study's default model error: the paper's worst Table 1 condition (M_hat = 0.8 M)."""


def add_two_link_arguments(p: argparse.ArgumentParser) -> None:
    """Options that only the two-link leg uses (for the lead's parsers; all optional)."""
    p.add_argument("--cycles", type=int, default=None, metavar="N", help="two-link: gait cycles to run (instead of --duration)")
    p.add_argument("--speed-change", nargs=2, type=float, default=None, metavar=("T", "V"), help="two-link: walk at V m/s from time T")


def csv_columns(joints: tuple[str, ...] = JOINT_NAMES) -> list[str]:
    """``t``, then per joint ``theta_h_<j>, theta_<j>, theta_hat_<j>, tau_h_<j>, ...``, then the gait and engine scalars."""
    return [*CSV_LEAD, *(f"{f}_{j}" for j in joints for f in CSV_PER_JOINT), *CSV_TAIL]


def _err(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def simulate_walking(args: argparse.Namespace) -> int:
    """``mipexo simulate --leg {two-link,bilateral} --pilot gait --speed V --csv PATH ...``; returns the exit code."""
    from sim.legs import leg_spec
    from sim.metrics import metrics
    from sim.scenarios import build_engine, run_trial

    leg_name = getattr(args, "leg", "two-link")
    desc = leg_spec(leg_name)
    joints = desc.joints
    pilot_kind = getattr(args, "pilot", "gait")
    if pilot_kind not in (*desc.pilots, "sine"):  # "sine" is the 1-DOF default; the walking legs walk
        return _err(f"--pilot = {pilot_kind!r} is not allowed with --leg {leg_name}: must be " + " or ".join(map(repr, desc.pilots)))
    speed = float(getattr(args, "speed", 1.0))
    rate = float(getattr(args, "rate", 1000.0))
    if not (200.0 <= rate <= 2000.0):
        return _err(f"--rate = {rate} is not allowed: must be in [200, 2000] Hz")
    controller = getattr(args, "controller", "mip")
    model_error = float(getattr(args, "model_error", DEFAULT_MODEL_ERROR))
    accel = getattr(args, "accel", "measured")
    mode = getattr(args, "predictor", "ilc") or "ilc"
    for opt in ("set",):
        if getattr(args, opt, None):
            print(f"warning: --{opt} is not supported with --leg {leg_name} yet; ignored", file=sys.stderr)
    try:
        pilot = desc.make_pilot(desc.pilots[0], speed=speed)
        change = getattr(args, "speed_change", None)
        if change:
            pilot.set_speed(float(change[1]), float(change[0]))
        engine = build_engine(leg=leg_name, controller=controller, pilot=pilot, model_error=model_error, accel=accel, dt=1.0 / rate, predictor=mode)
    except ParameterError as exc:
        return _err(str(exc))
    cycles = getattr(args, "cycles", None)
    duration = pilot.duration(int(cycles)) if cycles else float(getattr(args, "duration", 10.0))
    if not (0.0 < duration <= 3600.0):
        return _err(f"--duration = {duration} is not allowed: must be in (0, 3600] s")
    t0 = time.perf_counter()
    log = run_trial(engine, duration)
    wall = time.perf_counter() - t0
    csv = Path(args.csv)
    csv.parent.mkdir(parents=True, exist_ok=True)
    cols = log.columns()
    names = csv_columns(joints)
    np.savetxt(csv, np.column_stack([cols[c] for c in names]), delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    m = metrics(log)
    pred = engine.predictor
    sidecar = {
        "command": "simulate",
        "leg": leg_name,
        "joints": list(joints),
        "controller": controller,
        "model_error": model_error,
        "accel": engine.controller.accel_params.to_dict(),
        "model": engine.controller.model.to_dict(),
        "gravity_model": engine.controller.gravity_model.to_dict(),
        "predictor": [p.to_dict() for p in pred.params],
        "dmp": pred.joints[0].dmp_params.to_dict(),
        "pretrained_on": "normal-walking pattern at 1.0 m/s (sim.gait)",
        "gains": engine.store.current.to_dict(),
        "safety": engine.safety.limits.to_dict(),
        "plant": engine.plant.describe(),
        "duration": duration,
        "rate": rate,
        "columns": names,
        "units": "rad, rad/s, N·m, s; joint coordinates: hip and knee flexion",
        "metrics": m,
        "faults": engine.safety.fault,
        "wall_seconds": wall,
    }
    Path(str(csv) + ".json").write_text(json.dumps(sidecar, indent=2, default=float))
    rrd = getattr(args, "rrd", None)
    if rrd:
        from console.recording.offline_rrd import write_rrd

        write_rrd(rrd, cols, json.loads(json.dumps(sidecar, default=float)), joints)
    print(
        f"{controller} at {speed:g} m/s, {duration:.2f} s, {m['cycles']} gait cycles: "
        + ", ".join(f"{j} RMSE {m[j]['rmse']:.3g} rad, RMS tau_h {m[j]['tau_h_rms']:.3g} N·m" for j in joints)
        + f"  -> {csv}"
    )
    return 0


simulate_two_link = simulate_walking
"""The two-link leg's ``simulate`` (the walking legs share one path)."""


# --- Table 2 / Fig. 11 ------------------------------------------------------------------------


def _one_run(job: tuple) -> tuple:
    speed, controller, model_error, accel, cycles = job
    from sim.legs import leg_spec
    from sim.metrics import metrics
    from sim.scenarios import build_engine, run_trial

    pilot = leg_spec("two-link").make_pilot("gait", speed=speed)
    eng = build_engine(leg="two-link", controller=controller, pilot=pilot, model_error=model_error, accel=accel)
    t0 = time.perf_counter()
    log = run_trial(eng, pilot.duration(cycles))
    m = metrics(log)
    m["fault"] = eng.safety.fault
    m["wall_seconds"] = time.perf_counter() - t0
    m["stride_period_s"] = pilot.period()
    m["cadence_steps_per_min"] = 120.0 / pilot.period()
    return speed, controller, m


def _slope(x, y) -> float:
    return float(np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)[0])


def hualex_study(
    speeds=(0.4, 0.6, 0.8, 1.0, 1.2),
    *,
    model_error: float = DEFAULT_MODEL_ERROR,
    accel: str = "measured",
    cycles: int = 12,
    jobs: int = 0,
    progress=None,
) -> dict:
    """Run SAC and MIP at each speed; returns the study as a JSON-ready dict."""
    import os

    jobs_list = [(float(v), c, model_error, accel, cycles) for v in speeds for c in ("sac", "mip")]
    n = jobs if jobs > 0 else min(len(jobs_list), os.cpu_count() or 1)
    results = {}
    if n > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=n) as ex:
            for k, (v, c, m) in enumerate(ex.map(_one_run, jobs_list)):
                results[(v, c)] = m
                if progress:
                    progress(k + 1, len(jobs_list))
    else:
        for k, job in enumerate(jobs_list):
            v, c, m = _one_run(job)
            results[(v, c)] = m
            if progress:
                progress(k + 1, len(jobs_list))
    rows = []
    for v in speeds:
        v = float(v)
        row = {"speed": v, "stride_period_s": results[(v, "sac")]["stride_period_s"], "cadence_steps_per_min": results[(v, "sac")]["cadence_steps_per_min"]}
        for c in ("sac", "mip"):
            m = results[(v, c)]
            row[c] = {
                j: {
                    "rmse": m[j]["rmse"],
                    "mae": m[j]["mae"],
                    "nmse": m[j]["nmse"],
                    "tau_h_rms": m[j]["tau_h_rms"],
                    "tau_h_peak": m[j]["tau_h_peak"],
                    "rmse_steady": m[j]["steady"]["rmse"],
                    "tau_h_rms_steady": m[j]["steady"]["tau_h_rms"],
                    "rmse_steady_swing": m[j]["steady_swing"]["rmse"],
                    "tau_h_rms_steady_swing": m[j]["steady_swing"]["tau_h_rms"],
                    "rmse_steady_stance": m[j]["steady_stance"]["rmse"],
                    "tau_h_rms_steady_stance": m[j]["steady_stance"]["tau_h_rms"],
                }
                for j in JOINT_NAMES
            }
            row[c]["cycles"] = m["cycles"]
            row[c]["fault"] = m["fault"]
        row["ratio_sac_over_mip"] = {
            j: {k: _safe_ratio(row["sac"][j][k], row["mip"][j][k]) for k in ("rmse", "tau_h_rms", "rmse_steady", "tau_h_rms_steady", "rmse_steady_swing", "tau_h_rms_steady_swing")}
            for j in JOINT_NAMES
        }
        rows.append(row)
    trend = {
        c: {
            j: {
                k + "_per_m_per_s": _slope([r["speed"] for r in rows], [r[c][j][k] for r in rows])
                for k in ("rmse", "tau_h_rms", "rmse_steady", "tau_h_rms_steady")
            }
            for j in JOINT_NAMES
        }
        for c in ("sac", "mip")
    }
    mip_better = all(
        r["mip"][j][k] < r["sac"][j][k] for r in rows for j in JOINT_NAMES for k in ("rmse", "tau_h_rms", "rmse_steady", "tau_h_rms_steady")
    )
    return {
        "study": "HUALEX two-link swing leg, SAC vs MIP against walking speed (Table 2 / Fig. 11)",
        "model_error": model_error,
        "accel": accel,
        "cycles_per_run": cycles,
        "metric_note": "rmse = RMS of theta_h - theta over the whole run (rad); *_steady: second half of the gait cycles; "
        "swing/stance from the simulated foot contact; nmse = mse / var(theta_h). The paper's 'nMSE (rad)' behaves like an RMSE (docs/REPRODUCTION.md).",
        "rows": rows,
        "trend": trend,
        "mip_better_everywhere": mip_better,
    }


def _safe_ratio(a: float, b: float) -> float:
    return a / b if b > 0 else math.inf


def hualex_report(doc: dict) -> str:
    """A plain-text Table 2 / Fig. 11."""
    out = [
        f"HUALEX two-link leg: SAC vs MIP against walking speed (model error {doc['model_error']:.0%}, accel {doc['accel']}, "
        f"{doc['cycles_per_run']} gait cycles per run; whole-run figures, steady state in brackets)",
        "",
        f"{'speed':>6} {'stride':>7} | {'joint':5} | {'RMSE SAC (rad)':>22} {'RMSE MIP (rad)':>22} {'ratio':>6} | {'RMS tau_h SAC':>18} {'RMS tau_h MIP':>18} {'ratio':>6}",
    ]
    for r in doc["rows"]:
        for j in JOINT_NAMES:
            s, m = r["sac"][j], r["mip"][j]
            out.append(
                f"{r['speed']:6.2f} {r['stride_period_s']:6.2f}s | {j:5} | {s['rmse']:.2e} ({s['rmse_steady']:.2e}) {m['rmse']:.2e} ({m['rmse_steady']:.2e}) "
                f"{s['rmse'] / m['rmse']:6.1f} | {s['tau_h_rms']:7.3f} ({s['tau_h_rms_steady']:6.3f}) {m['tau_h_rms']:7.3f} ({m['tau_h_rms_steady']:6.3f}) "
                f"{s['tau_h_rms'] / m['tau_h_rms']:6.1f}"
            )
    out.append("")
    out.append("Trend against speed (least-squares slope of the whole-run figures, per m/s):")
    for j in JOINT_NAMES:
        ts, tm = doc["trend"]["sac"][j], doc["trend"]["mip"][j]
        out.append(
            f"  {j:5}: RMSE  SAC {ts['rmse_per_m_per_s']:+.2e}  MIP {tm['rmse_per_m_per_s']:+.2e} rad;   "
            f"RMS tau_h  SAC {ts['tau_h_rms_per_m_per_s']:+.3f}  MIP {tm['tau_h_rms_per_m_per_s']:+.3f} N·m"
        )
    out.append("")
    out.append("MIP below SAC for hip and knee, in RMSE and RMS tau_h, at every speed: " + ("yes" if doc["mip_better_everywhere"] else "NO"))
    return "\n".join(out)


def reproduce_hualex(args: argparse.Namespace) -> int:
    """``mipexo reproduce --hualex [--json PATH]``; returns 0 when MIP beats SAC everywhere, else 1."""
    accel = getattr(args, "accel", "measured")
    me = getattr(args, "model_error", None)
    model_error = DEFAULT_MODEL_ERROR if me is None else float(me)
    if not (0.0 <= model_error < 1.0):
        return _err(f"--model-error = {model_error} is not allowed: must be in [0, 1)")
    cycles = int(getattr(args, "cycles", None) or 12)
    jobs = int(getattr(args, "jobs", 0) or 0)

    def bar(done: int, total: int) -> None:
        print(f"\r  {done}/{total} runs", end="", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    try:
        doc = hualex_study(model_error=model_error, accel=accel, cycles=cycles, jobs=jobs, progress=bar)
    except ParameterError as exc:
        return _err(str(exc))
    print(file=sys.stderr)
    doc["wall_seconds"] = time.perf_counter() - t0
    print(hualex_report(doc))
    path = getattr(args, "json", None)
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(doc, indent=2, default=float))
    return 0 if doc["mip_better_everywhere"] else 1

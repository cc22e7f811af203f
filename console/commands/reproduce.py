"""``mipexo reproduce``: Table 1 of the paper, measured, beside the paper's figures."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

RUNS = (("sac", "sac", "robust"), ("mip_paper", "mip", "paper"), ("mip", "mip", "robust"))
METRICS = ("rmse", "mae", "mse", "nmse", "tau_h_rms", "tau_h_peak", "rmse_steady")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.add_argument("--accel", choices=("measured", "implicit"), default="measured", help="acceleration source of eq. 7 (default measured)")
    p.add_argument("--jobs", type=int, default=0, help="worker processes (default: one per core)")
    p.add_argument("--warm-start", action="store_true", help="also the sine conditions with MIP started from an earlier trial's learned state")
    p.add_argument("--hualex", action="store_true", help="the two-link HUALEX study (Table 2 / Fig. 11) instead")
    p.add_argument("--model-error", type=float, default=None, metavar="E", help="--hualex: model error (default 0.2); Table 1 fixes its own")
    p.add_argument("--cycles", type=int, default=None, metavar="N", help="--hualex: gait cycles per run (default 12)")
    p.add_argument("--catalog", metavar="PATH", help="also file every run in this trial catalogue (origin reproduce; Table 1 only)")


def _one(cond_index: int, key: str, controller: str, predictor: str, accel: str) -> tuple[int, str, dict]:
    from sim.scenarios import TABLE1, build_engine, metrics, run_trial

    cond = TABLE1[cond_index]
    eng = build_engine(controller=controller, predictor=predictor, accel=accel, pilot=cond.pilot, model_error=cond.model_error)
    log = run_trial(eng, cond.duration)
    m = metrics(log)
    m["fault"] = eng.safety.fault
    return cond_index, key, m


def reproduce(accel: str = "measured", jobs: int = 0, progress=None) -> dict:
    """Run every condition x controller; returns the JSON document."""
    from sim.scenarios import PAPER_TABLE1, TABLE1

    tasks = [(i, key, ctrl, pred, accel) for i in range(len(TABLE1)) for key, ctrl, pred in RUNS]
    results: dict[int, dict] = {i: {} for i in range(len(TABLE1))}
    jobs = jobs or min(len(tasks), os.cpu_count() or 1)
    done = 0
    if jobs <= 1:
        for t in tasks:
            i, key, m = _one(*t)
            results[i][key] = m
            done += 1
            if progress:
                progress(done, len(tasks))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for fut in as_completed([pool.submit(_one, *t) for t in tasks]):
                i, key, m = fut.result()
                results[i][key] = m
                done += 1
                if progress:
                    progress(done, len(tasks))
    conditions = []
    for i, cond in enumerate(TABLE1):
        conditions.append(
            {
                "name": cond.name,
                "model_error": cond.model_error,
                "pilot": cond.pilot,
                "duration": cond.duration,
                "results": results[i],
                "paper": PAPER_TABLE1[cond.name],
            }
        )
    return {"accel": accel, "conditions": conditions}


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else math.inf


def report(doc: dict) -> str:
    """The human-readable table (and the verdicts)."""
    lines = [f"Table 1 reproduction (acceleration source: {doc['accel']}); angles in rad, torques in N·m", ""]
    head = f"{'condition':38s} {'controller':10s} " + " ".join(f"{m:>11s}" for m in METRICS)
    lines.append(head)
    lines.append("-" * len(head))
    for c in doc["conditions"]:
        r = c["results"]
        for key in ("sac", "mip_paper", "mip"):
            lines.append(f"{c['name'][:38]:38s} {key:10s} " + " ".join(f"{r[key][m]:11.3e}" for m in METRICS))
        sac, mip, pap = r["sac"], r["mip"], r["mip_paper"]
        paper_ratio = _ratio(c["paper"]["sac"], c["paper"]["mip"])
        lines.append(
            f"{'':38s} {'SAC/MIP':10s} rmse {_ratio(sac['rmse'], mip['rmse']):.2f} (whole run), "
            f"{_ratio(sac['rmse_steady'], mip['rmse_steady']):.2f} (steady), RMS tau_h {_ratio(sac['tau_h_rms'], mip['tau_h_rms']):.2f}; "
            f"SAC/MIP-paper rmse {_ratio(sac['rmse'], pap['rmse']):.2f}; "
            f"paper: nMSE MIP {c['paper']['mip']:g}, SAC {c['paper']['sac']:g} -> {paper_ratio:.1f}"
        )
        if c["pilot"] == "multi":
            lines.append(f"{'':38s} per gait cycle: start s, rmse SAC / MIP, peak |tau_h| SAC / MIP")
            for a, b in zip(sac["cycles"], mip["cycles"]):
                flag = "" if b["tau_h_peak"] <= 1.5 * a["tau_h_peak"] else "  <- MIP peak above 1.5x SAC"
                lines.append(f"{'':40s} {a['start']:5.2f}  {a['rmse']:.2e} / {b['rmse']:.2e}   {a['tau_h_peak']:.2e} / {b['tau_h_peak']:.2e}{flag}")
        whole, steady = _ratio(sac["rmse"], mip["rmse"]), _ratio(sac["rmse_steady"], mip["rmse_steady"])
        if whole >= paper_ratio:
            verdict = f"paper's {paper_ratio:.1f}x reached over the whole run ({whole:.2f}x)"
        elif steady >= paper_ratio:
            verdict = (
                f"paper's {paper_ratio:.1f}x reached after learning ({steady:.1f}x), not over the whole run ({whole:.2f}x): "
                "the first gait cycle runs before anything is learned (the robust predictor replays the pilot there: 2x)"
            )
        else:
            verdict = (
                f"paper's {paper_ratio:.1f}x NOT reached ({whole:.2f}x whole run, {steady:.2f}x steady): at each pattern switch "
                "the gate hands the pilot back to SAC for the switch cycle and one clean cycle to learn from"
            )
        lines.append(f"{'':38s} {'verdict':10s} {verdict}")
        lines.append("")
    lines.append(
        "Absolute figures: with the paper's 0.3 x 0.03 x 0.03 m aluminium link SAC already tracks to ~3e-5 rad "
        "(J_e = J/alpha), so the paper's 0.015-0.295 'nMSE (rad)' cannot be reached from its stated parameters; compare ratios."
    )
    lines.append(
        "MIP-paper (features [z, sqrt(E0)], learning the exoskeleton's own angle, as printed) replays the lagging exoskeleton and "
        "cannot represent a sine exactly (~1e-3 rad), so it does worse than SAC here (docs/PAPER.md)."
    )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.hualex:
        from console.commands.two_link import reproduce_hualex

        if getattr(args, "catalog", None):
            print("error: --catalog files Table 1's runs only (the two-link study is not filed yet: docs/CATALOG.md)", file=sys.stderr)
            return 2
        return reproduce_hualex(args)
    if args.model_error is not None or args.cycles is not None:
        print("error: --model-error and --cycles apply to --hualex only (Table 1 fixes its conditions)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()

    def bar(done: int, total: int) -> None:
        frac = done / total
        print(f"\r[{'#' * int(30 * frac):<30}] {done}/{total} runs, {time.perf_counter() - t0:5.1f} s", end="", file=sys.stderr, flush=True)

    doc = reproduce(args.accel, args.jobs, bar)
    if args.warm_start:
        from sim.warm_start import warm_table1

        doc["warm_start"] = warm_table1(args.accel)
    doc["wall_seconds"] = time.perf_counter() - t0
    print(file=sys.stderr)
    print(report(doc))
    for w in doc.get("warm_start", []):
        print(f"warm start, {w['name']}: SAC/MIP rmse whole run {w['ratio_whole_warm']:.1f} warm vs {w['ratio_whole_cold']:.2f} cold; steady {w['ratio_steady_warm']:.1f} warm")
    print(f"\n{doc['wall_seconds']:.1f} s wall")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2))
    if getattr(args, "catalog", None):
        from backend.gains import Gains
        from console.catalog._offline import file_offline_trial

        for c in doc["conditions"]:
            for key, controller, predictor in RUNS:
                m = c["results"][key]
                file_offline_trial(args.catalog, origin="reproduce", controller=controller, pilot=c["pilot"], predictor=predictor, leg="1dof", rate=1000.0, ticks=int(round(c["duration"] * 1000.0)), gains=Gains().to_dict(), metrics=m, files={"json": args.json}, fault=m.get("fault"), meta={"condition": c["name"], "run": key, "model_error": c["model_error"], "accel": doc["accel"]})
        print(f"{len(doc['conditions']) * len(RUNS)} runs filed in {args.catalog}")
    return 0

"""``mipexo robustness``: SAC vs MIP on a seeded suite of gaits the predictor has never seen.

Cases (sim.robustness): amplitude, period (not whole ticks), waveform (sine,
harmonics, the knee gait curve), chirp, amplitude and frequency steps, heel-strike
jitter/delay/misses, sensor noise, model error 0-20 %, coupling-estimate error
+-30 %, both presets.  Prints a summary, writes JSON (``--json``) and a PNG plot
of SAC/MIP per case (``--plot``; default: beside the JSON, else robustness.png).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    from backend.control import PREDICTOR_MODES

    p.add_argument("--json", metavar="PATH", help="write every case and the summary as JSON")
    p.add_argument("--cases", type=int, default=48, metavar="N", help="number of seeded cases (default 48, at least 1)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the case draw (default 0)")
    p.add_argument("--duration", type=float, default=16.0, metavar="S", help="simulated seconds per case (default 16)")
    p.add_argument("--predictor", choices=PREDICTOR_MODES, default=None, help="predictor under test (default robust)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--plot", metavar="PATH", help="PNG of SAC/MIP per case (default: JSON path with .png, else robustness.png)")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")


def _one(case: dict, predictor: str) -> dict:
    from sim.robustness import run_case

    return run_case(case, predictor)


def run_suite(cases: list[dict], predictor: str, jobs: int = 2, progress=None) -> list[dict]:
    """Run every case (in ``jobs`` processes) and return the results in case order."""
    results: dict[str, dict] = {}
    if jobs <= 1:
        for c in cases:
            results[c["name"]] = _one(c, predictor)
            if progress:
                progress(len(results), len(cases), c["name"])
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futs = {pool.submit(_one, c, predictor): c["name"] for c in cases}
            for fut in as_completed(futs):
                results[futs[fut]] = fut.result()
                if progress:
                    progress(len(results), len(cases), futs[fut])
    return [results[c["name"]] for c in cases]


def plot(results: list[dict], path: str) -> None:
    """Bars of SAC/MIP (last half, whole run) per case, log scale, with the targets drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = len(results)
    x = np.arange(n)
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(max(10, 0.28 * n), 8), sharex=True)
    col = ["tab:blue" if r["preset"] == "paper" else "tab:orange" for r in results]
    ax.bar(x - 0.2, [r["ratio_last_half"] for r in results], 0.4, color=col, label="last half")
    ax.bar(x + 0.2, [r["ratio_whole"] for r in results], 0.4, color=col, alpha=0.45, label="whole run")
    ax.set_yscale("log")
    for y, s in ((1.0, "SAC = MIP"), (1.5, "rig_like median target"), (3.0, "paper median target")):
        ax.axhline(y, color="k", lw=0.8, ls=":" if y > 1 else "-")
        ax.text(n - 0.5, y, s, ha="right", va="bottom", fontsize=7)
    ax.set_ylabel("SAC / MIP RMSE")
    ax.set_title("mipexo robustness: blue = paper preset, orange = rig_like (solid: last half, light: whole run)")
    bx.bar(x, [r["worst_cycle_peak_ratio"] for r in results], color=col)
    bx.axhline(1.5, color="r", lw=0.8)
    bx.axhline(1.0, color="k", lw=0.8)
    bx.set_ylabel("worst cycle: MIP / SAC peak |tau_h|")
    bx.set_yscale("log")
    bx.set_xticks(x)
    bx.set_xticklabels([r["name"] for r in results], rotation=90, fontsize=6)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(doc: dict) -> str:
    lines = [f"{'case':30s} {'SAC/MIP whole':>13s} {'last half':>10s} {'tau_h RMS S/M':>13s} {'peak M/S':>9s} {'authority':>9s}"]
    for r in doc["cases"]:
        bad = [k for k, v in r["passed"].items() if not v]
        lines.append(
            f"{r['name']:30s} {r['ratio_whole']:13.2f} {r['ratio_last_half']:10.2f} "
            f"{r['tau_h_rms']['sac'] / r['tau_h_rms']['mip']:13.2f} {r['worst_cycle_peak_ratio']:9.2f} {r['authority']:9.2f}"
            + (f"   FAILS {', '.join(bad)}" if bad else "")
        )
    s = doc["summary"]
    lines.append("")
    for key in ("all", "paper", "rig_like"):
        b = s[key]
        if not b:
            continue
        lines.append(
            f"{key:9s} {b['cases']:3d} cases: SAC/MIP last half min {b['ratio_last_half']['min']:.2f} median {b['ratio_last_half']['median']:.2f}; "
            f"whole run min {b['ratio_whole']['min']:.2f} median {b['ratio_whole']['median']:.2f}; "
            f"RMS tau_h S/M min {b['tau_h_rms_ratio']['min']:.2f}; worst cycle peak M/S {b['worst_cycle_peak_ratio']['max']:.2f} "
            f"(worst: {b['worst_case']}, peak: {b['worst_peak_case']})"
        )
    lines.append("verdict: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in s["verdict"].items()))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from sim.robustness import make_cases, summarise

    if args.cases < 1 or args.jobs < 1 or not (2.0 <= args.duration <= 600.0):
        print("error: --cases and --jobs must be >= 1 and --duration in [2, 600] s", file=sys.stderr)
        return 2
    predictor = args.predictor or "robust"
    cases = make_cases(args.cases, args.seed, duration=args.duration)
    t0 = time.perf_counter()

    def bar(done: int, total: int, name: str) -> None:
        frac = done / total
        print(f"\r[{'#' * int(30 * frac):<30}] {done}/{total} cases, {time.perf_counter() - t0:5.1f} s  {name:30s}", end="", file=sys.stderr, flush=True)

    results = run_suite(cases, predictor, args.jobs, bar)
    print(file=sys.stderr)
    doc = {"predictor": predictor, "seed": args.seed, "duration": args.duration, "cases": results, "summary": summarise(results)}
    doc["wall_seconds"] = time.perf_counter() - t0
    print(report(doc))
    print(f"\n{len(results)} cases, predictor {predictor}, {doc['wall_seconds']:.1f} s wall")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2))
    if not args.no_plot:
        path = args.plot or (str(Path(args.json).with_suffix(".png")) if args.json else "robustness.png")
        plot(results, path)
        print(f"plot: {path}")
    return 0

"""``mipexo bench``: tick cost, offline speed and the time of ``reproduce`` (``--live``, ``--can``: the live paths; ``--soak``: memory and lost ticks over a long recorded trial)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.add_argument("--live", action="store_true", help="benchmark the live console (engine process + console + headless browser)")
    p.add_argument("--can", action="store_true", help="benchmark the CAN round trip (virtual bus and loopback transport)")
    p.add_argument("--soak", action="store_true", help="one long recorded trial on the live console: ticks lost, console and engine memory growth (MB/min)")
    p.add_argument("--sweep", action="store_true", help="benchmark studies: Dask overhead per point, 2 vs 1 workers, simulated s per wall s")
    p.add_argument("--duration", type=float, default=None, help="seconds to run: --live (default 60), --soak (default 3600)")
    p.add_argument("--catalog", action="store_true", help="--live: four runs, without / with / with / without the trial catalogue filing the trial and every gain change (before/after in one run)")
    p.add_argument("--repeat", type=int, default=5, help="offline: repetitions of each timing (default 5)")


def _states(seconds: float = 4.0):
    """PlantStates of a real MIP trial, to replay into the controller alone."""
    from sim.scenarios import build_engine, run_trial

    states = []
    eng = build_engine(controller="mip", sink=lambda s, p, c, f: states.append(s))
    run_trial(eng, seconds)
    return states, eng


def _tick_cost(controller: str, states, *, learning: bool) -> list[float]:
    """Per-tick wall time (us) of predictor + controller + safety over ``states``."""
    from sim.scenarios import build_engine

    eng = build_engine(controller=controller)
    eng.start()
    pred, ctrl, safety, gains = eng.predictor, eng.controller, eng.safety, eng.store.current
    if not learning:
        states = [dataclasses.replace(s, gait_event=1 if i == 0 else 0) for i, s in enumerate(states)]
    run_pred = controller == "mip"
    idle = None
    out = []
    clock = time.perf_counter_ns
    for s in states:
        t0 = clock()
        p = pred.step(s, 1e-3, gains) if run_pred else idle
        if idle is None and not run_pred:
            idle = p = pred.step(s, 1e-3, gains)
        cmd = ctrl.step(s, p, gains)
        safety.check(s, cmd)
        out.append((clock() - t0) / 1000.0)
    return out


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def offline(repeat: int = 5) -> dict:
    from sim.scenarios import build_engine, run_trial

    states, _ = _states()
    res: dict = {"tick_us": {}}
    for name, ctrl, learning in (("sac", "sac", False), ("mip_no_learning", "mip", False), ("mip_learning_amortised", "mip", True)):
        runs = [_tick_cost(ctrl, states, learning=learning) for _ in range(repeat)]
        flat = [x for r in runs for x in r]
        res["tick_us"][name] = {
            "median": statistics.median(flat),
            "mean": statistics.fmean(flat),
            "p99": _pct(flat, 0.99),
            "max": max(flat),
        }
    speeds = []
    for _ in range(repeat):
        eng = build_engine(controller="mip")
        t0 = time.perf_counter()
        run_trial(eng, 10.0)
        speeds.append(10.0 / (time.perf_counter() - t0))
    res["offline_realtime_factor"] = {"median": statistics.median(speeds), "min": min(speeds), "runs": speeds}
    from console.commands.reproduce import reproduce

    t0 = time.perf_counter()
    reproduce()
    res["reproduce_seconds"] = time.perf_counter() - t0
    from console.bench.legs import LEG_TICK_GOALS_US, leg_ticks

    res["leg_tick_us"] = leg_ticks(repeat=max(1, min(3, repeat)))
    res["goals"] = {"mip_tick_median_us": 15.0, "offline_realtime_factor": 50.0, "reproduce_seconds": 10.0, "leg_tick_median_us": LEG_TICK_GOALS_US}
    return res


def run(args: argparse.Namespace) -> int:
    doc: dict = {}
    if args.duration is None:
        args.duration = 3600.0 if args.soak else 60.0
    if args.soak:
        from console.bench.soak import format_soak, run_soak

        doc["soak"] = run_soak(args)
        print(format_soak(doc["soak"]))
    if args.live:
        from console.bench.live import format_live, run_live

        if getattr(args, "catalog", False):
            from types import SimpleNamespace

            runs: dict[str, list] = {"live_without_catalog": [], "live_with_catalog": []}
            for on in (False, True, True, False):  # A B B A: a drift of the host's load hits both alike
                key = "live_with_catalog" if on else "live_without_catalog"
                runs[key].append(run_live(SimpleNamespace(**{**vars(args), "catalog": on})))
                print(("with" if on else "without") + " the trial catalogue:\n" + format_live(runs[key][-1]), flush=True)
            doc.update(runs)
            for key, rs in runs.items():
                p99 = [r["period_error_us"]["p99"] for r in rs]
                print(f"{key}: period error p99 {', '.join(f'{v:.0f}' for v in p99)} µs (mean {sum(p99) / len(p99):.0f})")
        else:
            doc["live"] = run_live(args)
            print(format_live(doc["live"]))
    if args.can:
        from console.bench.can import run_can

        doc["can"] = run_can(args)
    if args.sweep:
        from console.study._bench import format_sweep, sweep_bench

        doc["sweep"] = sweep_bench()
        print(format_sweep(doc["sweep"]))
    if not (args.live or args.can or args.soak or args.sweep):
        doc["offline"] = r = offline(args.repeat)
        print("controller tick (predictor + controller + safety), us:")
        for k, v in r["tick_us"].items():
            print(f"  {k:24s} median {v['median']:6.2f}  mean {v['mean']:6.2f}  p99 {v['p99']:6.2f}  max {v['max']:8.1f}")
        f = r["offline_realtime_factor"]
        print(f"offline run (MIP, sine, 10 s): {f['median']:.1f} x real time (min {f['min']:.1f})  [goal >= 50]")
        print(f"mipexo reproduce: {r['reproduce_seconds']:.2f} s  [goal < 10]")
        print(f"MIP tick median: {r['tick_us']['mip_no_learning']['median']:.2f} us  [goal <= 15]")
        print("whole tick per leg (plant + predictor + SAC/MIP + safety, Engine.tick offline), us:")
        for k, v in r["leg_tick_us"].items():
            goal = f"  [goal <= {v['goal_median']:g}]" if v["goal_median"] else ""
            print(f"  {k:20s} median {v['median']:6.1f}  p99 {v['p99']:7.1f}{goal}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2))
    return 0

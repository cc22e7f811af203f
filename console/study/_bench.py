"""``mipexo bench --sweep``: what Dask costs per point, what a second worker buys, and the simulator's speed.

Measured side by side in one run on the same points (the 1-DOF leg, MIP, sine
pilot, the paper's bar): a direct in-process loop, and ``run_study`` (Parquet table
included) on a warm 1-worker and a warm 2-worker loopback LocalCluster (cluster
start-up excluded: a study pays it once).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from ._runner import evaluate, local_client
from ._spec import parse_spec

__all__ = ["sweep_bench", "format_sweep"]

GOALS = {"dask_overhead_per_point": 0.10, "speedup_2_vs_1": 1.8, "sim_s_per_wall_s_per_core": 200.0}


def _spec(n: int, duration: float):
    # distinct points (k_s varies a little) so nothing is cached anywhere
    ks = [80.0 + i for i in range(n)]
    return parse_spec({"study": {"name": "bench", "duration": duration, "seeds": [0]}, "grid": {"gains.k_s": ks}})


def _cpu_evaluate(point: dict) -> tuple[float, float]:
    """(CPU s of this thread, wall s) of one point: the same work timed where it runs."""
    t0, w0 = time.thread_time(), time.perf_counter()
    evaluate(point)
    return time.thread_time() - t0, time.perf_counter() - w0


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def sweep_bench(*, n_points: int = 32, duration: float = 4.0, rounds: int = 3) -> dict:
    """The figures of ``bench --sweep`` (see module docstring).

    The three ways run interleaved, ``rounds`` times, and each figure uses the best
    round of each way (the machine may be shared: the best round is the one least
    disturbed). The Dask ways are ``run_study`` itself, table and all. Each point is
    also timed where it runs in CPU time of its thread: what the trial costs in a worker
    process against the direct loop, whatever else the machine is doing.
    """
    import contextlib
    import statistics
    import tempfile

    from ._runner import run_study

    load0 = os.getloadavg()[0]
    spec = _spec(n_points, duration)
    pts = spec.points()
    _cpu_evaluate(pts[0])  # imports and first-call costs out of the way
    times: dict[str, list[float]] = {"direct": [], "dask_1": [], "dask_2": []}
    cpu: dict[str, list[float]] = {"direct": [], "dask_1": []}
    with contextlib.ExitStack() as stack:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="mipexo-bench-")))
        clients = {w: stack.enter_context(local_client(workers=w)) for w in (1, 2)}
        for w, c in clients.items():
            c.gather(c.map(_cpu_evaluate, _spec(2 * w, 0.5).points(), pure=False))  # warm every worker
        for k in range(rounds):
            got: list = []
            times["direct"].append(_timed(lambda: got.extend(_cpu_evaluate(p) for p in pts)))
            cpu["direct"] += [x[0] for x in got]
            for w, c in clients.items():
                times[f"dask_{w}"].append(_timed(lambda: run_study(spec, tmp / f"r{k}w{w}", client=c)))
        cpu["dask_1"] = [x[0] for x in clients[1].gather(clients[1].map(_cpu_evaluate, pts, pure=False))]
    best = {k: min(v) for k, v in times.items()}
    med = {k: statistics.median(v) for k, v in cpu.items()}
    res: dict = {"n_points": n_points, "duration_s": duration, "cores": os.cpu_count(), "rounds": rounds, "times_s": times}
    res.update({f"{k}_s": v for k, v in best.items()})
    res["direct_per_point_s"] = best["direct"] / n_points
    res["dask_1_per_point_s"] = best["dask_1"] / n_points
    res["cpu_per_point_s"] = med
    res["dask_overhead_per_point"] = best["dask_1"] / best["direct"] - 1.0
    res["dask_cpu_overhead_per_point"] = med["dask_1"] / med["direct"] - 1.0
    res["speedup_2_vs_1"] = best["dask_1"] / best["dask_2"]
    res["sim_s_per_wall_s_per_core"] = n_points * duration / best["direct"]
    res["sim_s_per_cpu_s"] = duration / med["direct"]
    res["load_average_1min"] = [load0, os.getloadavg()[0]]
    res["goals"] = dict(GOALS)
    return res


def format_sweep(r: dict) -> str:
    busy = max(r["load_average_1min"]) > 0.5 * r["cores"]
    return "\n".join(
        [
            f"sweep throughput: {r['n_points']} points of {r['duration_s']:g} s (1-DOF, MIP, sine, paper's bar) on {r['cores']} cores, "
            f"best of {r['rounds']} interleaved rounds; 1-min load average {r['load_average_1min'][0]:.1f} -> {r['load_average_1min'][1]:.1f}"
            + ("  (a busy machine: wall-clock figures understate what the code does; CPU-time figures hold)" if busy else ""),
            f"  direct loop        {r['direct_s']:6.2f} s  ({1e3 * r['direct_per_point_s']:.1f} ms/point wall, "
            f"{1e3 * r['cpu_per_point_s']['direct']:.1f} ms CPU)",
            f"  Dask, 1 worker     {r['dask_1_s']:6.2f} s  ({1e3 * r['dask_1_per_point_s']:.1f} ms/point wall, "
            f"{1e3 * r['cpu_per_point_s']['dask_1']:.1f} ms CPU in the worker): overhead per point {100 * r['dask_overhead_per_point']:+.1f} % wall, "
            f"{100 * r['dask_cpu_overhead_per_point']:+.1f} % CPU  [goal <= +10 %]",
            f"  Dask, 2 workers    {r['dask_2_s']:6.2f} s: {r['speedup_2_vs_1']:.2f}x the throughput of 1  [goal >= 1.8x on 2 cores]",
            f"  simulator          {r['sim_s_per_wall_s_per_core']:.0f} simulated s per wall s per core, "
            f"{r['sim_s_per_cpu_s']:.0f} per CPU s  [goal >= 200]",
        ]
    )

"""``mipexo bench --sweep``: what Dask costs per point, what a second worker buys, and the simulator's speed.

Measured side by side in one run on the same points (the 1-DOF leg, MIP, sine
pilot, the paper's bar): a direct in-process loop, a warm 1-worker and a warm
2-worker loopback LocalCluster (cluster start-up excluded: a study pays it once).
"""

from __future__ import annotations

import os
import time

from ._runner import evaluate, local_client
from ._spec import parse_spec

__all__ = ["sweep_bench", "format_sweep"]

GOALS = {"dask_overhead_per_point": 0.10, "speedup_2_vs_1": 1.8, "sim_s_per_wall_s_per_core": 200.0}


def _points(n: int, duration: float) -> list[dict]:
    # distinct points (k_s varies a little) so nothing is cached anywhere
    ks = [80.0 + i for i in range(n)]
    return parse_spec({"study": {"duration": duration, "seeds": [0]}, "grid": {"gains.k_s": ks}}).points()


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def sweep_bench(*, n_points: int = 16, duration: float = 4.0, rounds: int = 3) -> dict:
    """The figures of ``bench --sweep`` (see module docstring).

    The three ways run interleaved, ``rounds`` times, and each figure uses the best
    round of each way (the machine may be shared: the best round is the one least
    disturbed). ``worker_compute_per_point_s`` is the trial's own time measured inside
    the worker: the gap between it and the direct loop is the worker process's, not
    the scheduler's.
    """
    import contextlib
    import statistics

    load0 = os.getloadavg()[0]
    pts = _points(n_points, duration)
    evaluate(pts[0])  # imports and first-call costs out of the way
    times: dict[str, list[float]] = {"direct": [], "dask_1": [], "dask_2": []}
    inner: dict[str, list[float]] = {"direct": [], "dask_1": []}
    with contextlib.ExitStack() as stack:
        clients = {w: stack.enter_context(local_client(workers=w)) for w in (1, 2)}
        for w, c in clients.items():
            c.gather(c.map(evaluate, _points(2 * w, 0.5), pure=False))  # warm every worker
        for _ in range(rounds):
            rows: list = []
            times["direct"].append(_timed(lambda: rows.extend(evaluate(p) for p in pts)))
            inner["direct"].append(statistics.median(r["wall_s"] for r in rows))
            for w, c in clients.items():
                got: list = []
                times[f"dask_{w}"].append(_timed(lambda: got.extend(c.gather(c.map(evaluate, pts, pure=False)))))
                if w == 1:
                    inner["dask_1"].append(statistics.median(r["wall_s"] for r in got))
    best = {k: min(v) for k, v in times.items()}
    res: dict = {"n_points": n_points, "duration_s": duration, "cores": os.cpu_count(), "rounds": rounds, "times_s": times}
    res.update({f"{k}_s": v for k, v in best.items()})
    res["direct_per_point_s"] = best["direct"] / n_points
    res["dask_1_per_point_s"] = best["dask_1"] / n_points
    res["worker_compute_per_point_s"] = min(inner["dask_1"])
    res["direct_compute_per_point_s"] = min(inner["direct"])
    res["dask_overhead_per_point"] = best["dask_1"] / best["direct"] - 1.0
    res["speedup_2_vs_1"] = best["dask_1"] / best["dask_2"]
    res["sim_s_per_wall_s_per_core"] = n_points * duration / best["direct"]
    res["load_average_1min"] = [load0, os.getloadavg()[0]]
    res["goals"] = dict(GOALS)
    return res


def format_sweep(r: dict) -> str:
    return "\n".join(
        [
            f"sweep throughput: {r['n_points']} points of {r['duration_s']:g} s (1-DOF, MIP, sine, paper's bar) on {r['cores']} cores, "
            f"best of {r['rounds']} interleaved rounds; 1-min load average {r['load_average_1min'][0]:.1f} -> {r['load_average_1min'][1]:.1f}"
            + ("  (a busy machine: the figures below understate what the code does)" if max(r["load_average_1min"]) > 0.5 * r["cores"] else ""),
            f"  direct loop        {r['direct_s']:6.2f} s  ({1e3 * r['direct_per_point_s']:.1f} ms/point)",
            f"  Dask, 1 worker     {r['dask_1_s']:6.2f} s  ({1e3 * r['dask_1_per_point_s']:.1f} ms/point): "
            f"overhead {100 * r['dask_overhead_per_point']:+.1f} % per point  [goal <= +10 %]",
            f"    of which the trial itself, timed inside: {1e3 * r['worker_compute_per_point_s']:.1f} ms in the worker, "
            f"{1e3 * r['direct_compute_per_point_s']:.1f} ms in the direct loop",
            f"  Dask, 2 workers    {r['dask_2_s']:6.2f} s: {r['speedup_2_vs_1']:.2f}x the throughput of 1  [goal >= 1.8x on 2 cores]",
            f"  simulator          {r['sim_s_per_wall_s_per_core']:.0f} simulated s per wall s per core  [goal >= 200]",
        ]
    )

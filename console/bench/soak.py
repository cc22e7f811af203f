"""``mipexo bench --soak``: one long recorded trial on the live console; ticks lost and memory growth.

The console (runtime + API server, with a client polling ``/api/status`` once a
second) runs one recorded 1-DOF MIP trial for ``--duration`` seconds (default
1 h).  Every ``sample_every`` seconds it samples the private resident memory
(``VmRSS - RssShmem``: the shared-memory ring's pages, touched once in the
first minute, are not growth) of the console and the engine process, and the
recorder's counts.  The growth is the slope of a least-squares line through
the samples after ``warmup`` seconds, in MB/min.  Goals (issue 10): 0 ticks
lost, growth <= 1 MB/min in both processes.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import threading
import time

import numpy as np

__all__ = ["run_soak", "format_soak", "private_rss_mb"]

GOAL_MB_PER_MIN = 1.0


def private_rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` without shared memory (MB), from /proc/<pid>/status."""
    vals: dict[str, float] = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key = line.split(":", 1)[0]
            if key in ("VmRSS", "RssShmem"):
                vals[key] = int(line.split()[1]) / 1024.0
    return vals.get("VmRSS", float("nan")) - vals.get("RssShmem", 0.0)


def _slope_mb_per_min(t: np.ndarray, y: np.ndarray) -> float:
    if len(t) < 2:
        return float("nan")
    return float(np.polyfit(t, y, 1)[0] * 60.0)


def run_soak(args: argparse.Namespace, *, sample_every: float = 10.0, warmup: float = 120.0) -> dict:
    """Run the soak; returns the figures (and prints a line per sample)."""
    import httpx

    from console.live.runtime import Runtime
    from console.web.api import ApiServerThread, create_app

    duration = float(args.duration)
    tmp = tempfile.mkdtemp(prefix="mipexo-soak-")
    samples: list[tuple[float, float, float, int, int, int]] = []
    stop_poll = threading.Event()
    try:
        with Runtime(recordings=tmp, rate=1000.0, record=True) as rt:
            api = ApiServerThread(create_app(rt), port=_free_port()).start()

            def poll() -> None:
                with httpx.Client(base_url=api.url, timeout=5.0) as c:
                    while not stop_poll.wait(1.0):
                        try:
                            c.get("/api/status")
                        except httpx.HTTPError:
                            pass

            poller = threading.Thread(target=poll, name="soak-poll", daemon=True)
            poller.start()
            rt.start_trial(controller="mip", duration=duration, source="soak")
            epid = rt.engine_pid
            t0 = time.monotonic()
            while True:
                now = time.monotonic() - t0
                rec = rt.status()["recording"] or {}
                samples.append((now, private_rss_mb(os.getpid()), private_rss_mb(epid), rec.get("ticks_kept", 0), rec.get("ticks_lost", 0), rt.reader.lost))
                print(
                    f"  {now:7.0f} s  console {samples[-1][1]:7.1f} MB  engine {samples[-1][2]:6.1f} MB  kept {samples[-1][3]:9d}  lost {samples[-1][4]}",
                    flush=True,
                )
                if now >= duration or rt.fault is not None:
                    break
                time.sleep(min(sample_every, max(0.0, duration - now)))
            t_stop = time.monotonic()
            done = rt.stop_trial(source="soak")
            stop_s = time.monotonic() - t_stop
            st = rt.status()
            stop_poll.set()
            poller.join(3.0)
            api.stop()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    a = np.array(samples, dtype=float)
    keep = a[:, 0] >= min(warmup, 0.5 * duration)
    s = done["recording_summary"] or {}
    ticks = int(done["ticks"] or 0)
    out = {
        "duration_s": duration,
        "ticks": ticks,
        "ticks_kept": s.get("ticks_kept"),
        "ticks_lost": s.get("ticks_lost"),
        "ticks_without_sample": s.get("ticks_without_sample"),
        "ring_lost": int(a[-1, 5]),
        "recording_bytes": s.get("bytes"),
        "bytes_per_tick": (s["bytes"] / ticks) if ticks and s.get("bytes") else None,
        "recording_failed": s.get("failed"),
        "stop_s": stop_s,
        "fault": st["fault"],
        "loop_overruns": st["loop"]["overruns"],
        "console_mb": {"first": float(a[0, 1]), "last": float(a[-1, 1]), "max": float(a[:, 1].max())},
        "engine_mb": {"first": float(a[0, 2]), "last": float(a[-1, 2]), "max": float(a[:, 2].max())},
        "console_mb_per_min": _slope_mb_per_min(a[keep, 0], a[keep, 1]),
        "engine_mb_per_min": _slope_mb_per_min(a[keep, 0], a[keep, 2]),
        "fit_from_s": float(a[keep, 0][0]) if keep.any() else None,
        "samples": [list(map(float, r)) for r in samples],
        "goals": {"ticks_lost": 0, "mb_per_min": GOAL_MB_PER_MIN},
    }
    return out


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def format_soak(r: dict) -> str:
    ok = lambda good: "ok" if good else "MISSED"  # noqa: E731
    lost = (r["ticks_lost"] or 0) + (r["ticks_without_sample"] or 0)
    return "\n".join(
        [
            f"soak: {r['duration_s']:.0f} s recorded MIP trial, {r['ticks']} ticks; fault {r['fault']}; loop overruns {r['loop_overruns']}",
            f"  ticks kept {r['ticks_kept']}, lost {r['ticks_lost']}, without a sample {r['ticks_without_sample']} (ring lost {r['ring_lost']})  [goal 0 lost: {ok(lost == 0)}]",
            f"  recording {(r['recording_bytes'] or 0) / 1e6:.1f} MB, {r['bytes_per_tick'] or 0:.0f} B/tick; failed: {r['recording_failed']}; Stop took {r['stop_s']:.3f} s",
            f"  console memory {r['console_mb']['first']:.1f} -> {r['console_mb']['last']:.1f} MB: {r['console_mb_per_min']:+.3f} MB/min (fit from {r['fit_from_s']:.0f} s)"
            f"  [goal <= {GOAL_MB_PER_MIN:g}: {ok(r['console_mb_per_min'] <= GOAL_MB_PER_MIN)}]",
            f"  engine memory  {r['engine_mb']['first']:.1f} -> {r['engine_mb']['last']:.1f} MB: {r['engine_mb_per_min']:+.3f} MB/min"
            f"  [goal <= {GOAL_MB_PER_MIN:g}: {ok(r['engine_mb_per_min'] <= GOAL_MB_PER_MIN)}]",
        ]
    )

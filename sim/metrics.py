"""The figures of a trial, for a leg of any number of joints (one function, :func:`metrics`).

Per joint: the tracking error e = theta_h - theta (rad) and the interaction
torque tau_h (N·m) over the whole run -- ``rmse``, ``mae``, ``mse``,
``nmse`` (= mse / var(theta_h)), ``tau_h_rms``, ``tau_h_peak`` -- and over the
steady state.  The paper's "nMSE (rad)" behaves like an RMSE; each figure is
reported under its own name (docs/REPRODUCTION.md).

The shape of the answer is part of two published documents and stays as it
was: a 1-DOF leg gives Table 1's flat record (whole run, per gait cycle,
steady state = the last half of the cycles, a trailing fragment shorter than
half a cycle dropped); a leg of N > 1 joints gives one record per joint name
(steady state from the middle gait event to the last one, split by foot
contact into swing and stance).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["metrics", "stats"]


def stats(e: np.ndarray, theta_h: np.ndarray, tau_h: np.ndarray) -> dict[str, float]:
    """Whole-sample figures of an error ``e``, the pilot's angle and the interaction torque (NaN when empty)."""
    if e.size == 0:
        return {"rmse": math.nan, "mae": math.nan, "mse": math.nan, "nmse": math.nan, "tau_h_rms": math.nan, "tau_h_peak": math.nan}
    mse = float(np.mean(e * e))
    var = float(np.var(theta_h))
    return {
        "rmse": math.sqrt(mse),
        "mae": float(np.mean(np.abs(e))),
        "mse": mse,
        "nmse": mse / var if var > 0 else math.nan,
        "tau_h_rms": float(np.sqrt(np.mean(tau_h * tau_h))),
        "tau_h_peak": float(np.max(np.abs(tau_h))),
    }


def metrics(log, *, steady_from: int | None = None) -> dict:
    """The figures of one run (a :class:`sim.log.TrialLog`).

    Args:
        log: the trial's log.
        steady_from: N > 1 joints: the steady state starts at this gait cycle
            (default: the second half of the complete cycles).

    Returns:
        1-DOF: rmse, mae, mse, nmse, tau_h_rms, tau_h_peak, rmse_steady,
        tau_h_rms_steady, cycles (list of {start, end, rmse, tau_h_peak, tau_h_rms}).
        N joints: ``{joint: {whole-run figures, steady, steady_swing, steady_stance}, "cycles": n,
        "steady_from_cycle": k, "steady_t": [start, end]}``.
    """
    if log.n_joints == 1:
        return _one_joint(log)
    return _per_joint(log, steady_from)


def _one_joint(log) -> dict:
    th_h, th, tau_h = log.column("theta_h"), log.column("theta"), log.column("tau_h")
    t = log.column("t")
    e = th_h - th
    out = stats(e, th_h, tau_h)
    starts = np.flatnonzero(log.column("gait_event") > 0)
    bounds = list(starts) + [len(t)]
    cycles = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a < 2:
            continue
        seg = e[a:b]
        cycles.append(
            {
                "start": float(t[a]),
                "end": float(t[b - 1]),
                "rmse": float(np.sqrt(np.mean(seg * seg))),
                "tau_h_peak": float(np.max(np.abs(tau_h[a:b]))),
                "tau_h_rms": float(np.sqrt(np.mean(tau_h[a:b] ** 2))),
            }
        )
    # a trailing fragment shorter than half a cycle is not a gait cycle
    if len(cycles) > 1 and (cycles[-1]["end"] - cycles[-1]["start"]) < 0.5 * (cycles[-2]["end"] - cycles[-2]["start"]):
        cycles.pop()
    out["cycles"] = cycles
    half = len(cycles) // 2
    if cycles:
        a = np.searchsorted(t, cycles[half]["start"])
        b = np.searchsorted(t, cycles[-1]["end"], side="right")
        seg = e[a:b]
        out["rmse_steady"] = float(np.sqrt(np.mean(seg * seg)))
        out["tau_h_rms_steady"] = float(np.sqrt(np.mean(tau_h[a:b] ** 2)))
    else:
        out["rmse_steady"] = out["rmse"]
        out["tau_h_rms_steady"] = out["tau_h_rms"]
    return out


def _per_joint(log, steady_from: int | None) -> dict:
    t = log.column("t")
    ev = np.flatnonzero(log.column("gait_event") > 0)
    stance = log.column("stance") > 0.5
    n_cycles = max(0, len(ev) - 1)
    k0 = (n_cycles // 2) if steady_from is None else min(steady_from, max(0, n_cycles - 1))
    a = ev[k0] if n_cycles else 0
    b = ev[-1] if n_cycles else len(t)
    sel = np.zeros(len(t), dtype=bool)
    sel[a:b] = True
    out: dict = {"cycles": n_cycles, "steady_from_cycle": int(k0), "steady_t": [float(t[a]), float(t[b - 1]) if b > 0 else 0.0]}
    for j, jn in enumerate(log.joints):
        th_h, th, tau = log.joint("theta_h", j), log.joint("theta", j), log.joint("tau_h", j)
        e = th_h - th
        d = stats(e, th_h, tau)
        d["steady"] = stats(e[sel], th_h[sel], tau[sel])
        d["steady_swing"] = stats(e[sel & ~stance], th_h[sel & ~stance], tau[sel & ~stance])
        d["steady_stance"] = stats(e[sel & stance], th_h[sel & stance], tau[sel & stance])
        out[jn] = d
    return out

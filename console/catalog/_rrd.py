"""Reading a trial's .rrd back for the catalogue: per-tick columns, log lines, gain series, metrics.

One pass over ``rerun.chunk.RrdReader(path).stream()`` (a file whose console was
killed is salvaged first, :func:`console.recording.recorder.salvage_rrd`).  The metrics
are :func:`sim.scenarios.metrics` -- the same figures as ``simulate`` and
``reproduce`` -- computed on the recorded ticks, plus per-mode figures where
MIP and SAC both ran in one trial.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from ..recording.recorder import PLOTTED, PLOTTED_TWO_LINK, salvage_rrd

__all__ = ["TrialData", "read_trial", "trial_metrics", "MODE_NAMES"]

MODE_NAMES = {1: "mip", 2: "sac"}
"""``state/mode`` values in a recording."""


@dataclass
class TrialData:
    """Everything the catalogue reads back from one trial's recording(s)."""

    columns: dict[str, np.ndarray]
    """Per-tick signals by ring field name (``theta``, ``tau_h``, ``gait_event``, ... ``tick``, ``t``), sorted by tick."""
    leg: str
    """"1dof" or "two-link" (from the recorded entities)."""
    logs: list[tuple[float, str, str]] = field(default_factory=list)
    """(engine time s, entity, text) of every log line (events, gain changes, recorder)."""
    gains: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Gain and simulation-knob series: name -> (engine times s, values)."""
    salvaged: list[tuple[Path, int]] = field(default_factory=list)
    """(readable file, bytes cut off) of each recording that ended mid-frame."""

    def column(self, name: str) -> np.ndarray:
        """A column by name (the :class:`sim.scenarios.TickLog` face, for :func:`sim.scenarios.metrics`)."""
        return self.columns[name]

    @property
    def n(self) -> int:
        return len(self.columns.get("tick", ()))


def _as_2d(col, width: int) -> np.ndarray:
    """A list<double> arrow column of rows of ``width`` values -> (rows, width), NaN where missing."""
    if col.null_count == 0:
        lens = np.asarray(col.value_lengths())
        if len(lens) and np.all(lens == width):
            return np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=float).reshape(-1, width)
    out = np.full((len(col), width), np.nan)
    for i, r in enumerate(col.to_pylist()):
        if r:
            k = min(width, len(r))
            out[i, :k] = r[:k]
    return out


def _seconds(col) -> np.ndarray:
    ns = np.asarray(col.to_numpy(zero_copy_only=False))
    return (ns.astype("timedelta64[ns]").view(np.int64) if ns.dtype.kind == "m" else ns.astype(np.int64)) * 1e-9


_CONTENT = ["+ /angles/**", "+ /torques/**", "+ /state/**", "+ /hip/**", "+ /knee/**", "+ /gait/**", "+ /gains/**", "+ /log/**", "+ /predictor/**"]
"""What the catalogue reads (the 3D legs, a third of a recording's chunks, are left in the file)."""


def read_trial(paths: str | os.PathLike | Iterable[str | os.PathLike]) -> TrialData:
    """Read the scalar columns, log lines and gain series of one trial (one or more .rrd parts).

    Raises:
        ValueError: a file that is not an .rrd.
        FileNotFoundError: a missing file.
    """
    from rerun.chunk import RrdReader

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    logs: list[tuple[float, str, str]] = []
    offline: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    gains: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    salvaged = []
    roots = {**PLOTTED, **PLOTTED_TWO_LINK}
    for path in paths:
        readable, cut = salvage_rrd(path)
        if cut:
            salvaged.append((readable, cut))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer" on a file whose writer was killed
            # filtered and compacted on rerun's side: a few hundred chunks instead of one per recorder flush
            store = RrdReader(str(readable)).stream().filter(content=_CONTENT, is_static=False).collect()
            for ch in store.stream():
                ent = ch.entity_path
                rb = ch.to_record_batch()
                names = rb.schema.names
                if "time" not in names:
                    continue
                t = _seconds(rb.column(names.index("time")))
                root = ent.lstrip("/")
                if root in roots and "tick" in names and "Scalars:scalars" in names:
                    tick = np.asarray(rb.column(names.index("tick")).to_numpy(zero_copy_only=False), dtype=np.int64)
                    y = _as_2d(rb.column(names.index("Scalars:scalars")), len(roots[root]))
                    parts.setdefault(root, []).append((tick, t, y))
                elif "tick" not in names and "Scalars:scalars" in names and ent.count("/") == 2 and not ent.startswith(("/gains/", "/log/")):
                    # an offline recording (console.recording.offline_rrd): one entity per signal, engine time only
                    y = _as_2d(rb.column(names.index("Scalars:scalars")), 1)[:, 0]
                    offline.setdefault(ent.rsplit("/", 1)[1], []).append((t, y))
                elif ent.startswith("/gains/") and "Scalars:scalars" in names:
                    y = _as_2d(rb.column(names.index("Scalars:scalars")), 1)[:, 0]
                    gains.setdefault(ent.removeprefix("/gains/"), []).append((t, y))
                elif ent.startswith("/log/") and "TextLog:text" in names:
                    for tt, txt in zip(t, rb.column(names.index("TextLog:text")).to_pylist()):
                        logs.append((float(tt), ent.removeprefix("/log/"), (txt or [""])[0]))
    two = "hip/angles" in parts
    wanted = PLOTTED_TWO_LINK if two else PLOTTED
    cols: dict[str, np.ndarray] = {}
    ref_tick = None
    for root, fields in wanted.items():
        chunks = parts.get(root, [])
        if not chunks:
            continue
        tick = np.concatenate([c[0] for c in chunks])
        tt = np.concatenate([c[1] for c in chunks])
        y = np.concatenate([c[2] for c in chunks])
        o = np.argsort(tick, kind="stable")
        tick, keep = np.unique(tick[o], return_index=True)
        tt, y = tt[o][keep], y[o][keep]
        if ref_tick is None:
            ref_tick = tick
            cols["tick"], cols["t"] = tick, tt
        for k, name in enumerate(fields):
            cols[name] = np.interp(ref_tick, tick, y[:, k]) if not np.array_equal(tick, ref_tick) and len(tick) else y[:, k]
    if not cols and offline:
        for k, v in offline.items():
            tt = np.concatenate([a for a, _ in v])
            y = np.concatenate([b for _, b in v])
            o = np.argsort(tt, kind="stable")
            if "t" not in cols:
                cols["t"], cols["tick"] = tt[o], np.arange(len(tt))
            cols[k] = y[o]
        cols.setdefault("gait_event", np.zeros(len(cols["t"])))  # not recorded offline: no per-cycle figures
    if two:  # the 1-DOF names carry the hip, as in the ring and the CSV
        for base in ("theta_h", "theta", "theta_hat", "tau_h", "tau_hat_h", "tau_c", "tau_cmd"):
            if f"{base}_hip" in cols:
                cols[base] = cols[f"{base}_hip"]
    series = {}
    for k, v in gains.items():
        t = np.concatenate([a for a, _ in v])
        y = np.concatenate([b for _, b in v])
        o = np.argsort(t, kind="stable")
        series[k] = (t[o], y[o])
    logs.sort(key=lambda r: r[0])
    return TrialData(columns=cols, leg="two-link" if two else "1dof", logs=logs, gains=series, salvaged=salvaged)


def _finite(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def trial_metrics(data: TrialData) -> dict:
    """The trial's figures at stop, from its recorded ticks (:func:`sim.scenarios.metrics`).

    Keys: ``ticks``, ``duration`` (s of engine time), ``rmse, mae, mse, nmse, tau_h_rms, tau_h_peak,
    rmse_steady, tau_h_rms_steady, cycles`` (list, per gait cycle); ``by_mode`` (``mip``/``sac``:
    rmse, tau_h_rms, ticks) where both modes ran; for the two-link leg ``joints`` (``hip``, ``knee``:
    the same figures) -- the top-level figures are the hip's.  Empty when nothing was recorded.
    """
    from sim.scenarios import metrics

    if data.n < 2:
        return {"ticks": data.n}
    out = {"ticks": data.n, "duration": float(data.columns["t"][-1] - data.columns["t"][0])}
    ok = np.isfinite(data.columns["theta"]) & np.isfinite(data.columns["theta_h"]) & np.isfinite(data.columns["tau_h"])
    view = _Masked(data.columns, ok)
    m = metrics(view)
    out.update(_finite({k: v for k, v in m.items() if k != "cycles"}))
    out["cycles"] = [_finite(c) for c in m["cycles"]]
    modes = data.columns.get("mode")
    if modes is not None:
        by = {}
        for code, name in MODE_NAMES.items():
            sel = ok & (np.round(modes) == code)
            if np.any(sel):
                e = data.columns["theta_h"][sel] - data.columns["theta"][sel]
                tau = data.columns["tau_h"][sel]
                by[name] = {"ticks": int(sel.sum()), "rmse": float(np.sqrt(np.mean(e * e))), "tau_h_rms": float(np.sqrt(np.mean(tau * tau)))}
        out["by_mode"] = by
        if "mip" in by and "sac" in by:
            out["sac_over_mip_rmse"] = by["sac"]["rmse"] / by["mip"]["rmse"] if by["mip"]["rmse"] > 0 else None
    if data.leg == "two-link":
        joints = {}
        for j in ("hip", "knee"):
            cols = dict(data.columns, theta_h=data.columns[f"theta_h_{j}"], theta=data.columns[f"theta_{j}"], tau_h=data.columns[f"tau_h_{j}"])
            mj = metrics(_Masked(cols, ok))
            joints[j] = _finite({k: v for k, v in mj.items() if k != "cycles"})
        out["joints"] = joints
    return out


class _Masked:
    """One joint's ``column`` face (what :func:`sim.scenarios.metrics` reads) over the rows where ``mask`` is true."""

    n_joints = 1

    def __init__(self, cols: dict[str, np.ndarray], mask: np.ndarray) -> None:
        self.cols, self.mask = cols, mask

    def column(self, name: str) -> np.ndarray:
        return self.cols[name][self.mask]

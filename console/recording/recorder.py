"""Rerun recordings: one .rrd per trial, every tick kept, written in ``send_columns`` batches.

The console's pump thread hands each batch of ring records to
:meth:`TrialRecorder.add`; :meth:`TrialRecorder.flush` (every ~100 ms) sends
them as columns on the ``time`` (engine time, s) and ``tick`` timelines.  Ticks
the recorder could not keep (the ring lapped the reader) are counted as
``ticks_lost``; ticks for which the engine published no sample (a plant read
that raised: no state to record) as ``ticks_without_sample``.  Both are logged
into the recording and reported -- never dropped silently.  The 3D legs and the interaction-torque arrow are logged at
``leg_rate`` Hz (decimated; the plots keep every tick).

Library code: takes and owns an explicit ``RecordingStream``; no global one.
Threading: every public method may be called from any thread (one lock).
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import time
from pathlib import Path
from typing import Iterable

import numpy as np
import rerun as rr

from .blueprint import ENTITY, trial_blueprint

__all__ = ["TrialRecorder", "salvage_rrd", "read_scalars", "PLOTTED", "PLOTTED_TWO_LINK"]

PLOTTED = {
    "angles": ("theta_h", "theta", "theta_hat"),
    "torques": ("tau_h", "tau_hat_h", "tau_c", "tau_cmd"),
    "state": ("phi", "authority", "fault", "gait_event", "mode", "period_err"),
}
"""Ring fields recorded every tick: entity ``/<root>`` holds one Scalars instance per field, in this order
(``period_err`` in µs).  :func:`read_scalars` addresses them as ``/<root>/<field>``."""

PLOTTED_TWO_LINK = {
    "hip/angles": ("theta_h_hip", "theta_hip", "theta_hat_hip"),
    "hip/torques": ("tau_h_hip", "tau_hat_h_hip", "tau_c_hip", "tau_cmd_hip"),
    "knee/angles": ("theta_h_knee", "theta_knee", "theta_hat_knee"),
    "knee/torques": ("tau_h_knee", "tau_hat_h_knee", "tau_c_knee", "tau_cmd_knee"),
    "gait": ("gait_phase", "stance", "speed", "authority_hip", "authority_knee"),
    "state": PLOTTED["state"],
}
"""What a two-link trial records every tick instead of :data:`PLOTTED` (the scalar columns carry
the hip there, already in ``/hip/*``): per-joint angles and torques named like the CSV, the gait
(pilot's phase in rad, foot contact, walking speed, predictor authority per joint) and the engine state."""

_COLORS = {
    "theta_h": (120, 120, 120),
    "theta": (31, 119, 180),
    "theta_hat": (255, 127, 14),
    "tau_h": (214, 39, 40),
    "tau_hat_h": (255, 127, 14),
    "tau_c": (44, 160, 44),
    "tau_cmd": (31, 119, 180),
}


def _quat_about_axis(axis, theta: np.ndarray) -> np.ndarray:
    """xyzw quaternions of rotations by ``theta`` about the unit ``axis``."""
    h = 0.5 * np.nan_to_num(theta)
    s = np.sin(h)
    return np.stack([axis[0] * s, axis[1] * s, axis[2] * s, np.cos(h)], axis=1)


def _quat_about_y(theta: np.ndarray) -> np.ndarray:
    """xyzw quaternions of rotations by ``theta`` about +y (theta = 0: leg hanging along -z)."""
    h = 0.5 * np.nan_to_num(theta)
    q = np.zeros((len(theta), 4))
    q[:, 1] = np.sin(h)
    q[:, 3] = np.cos(h)
    return q


class TrialRecorder:
    """Writes one trial to ``path``.

    Args:
        path: the .rrd file (parent directory created).
        trial_id: recording id (also the file stem).
        meta: trial description (controller, plant, parameters), logged once as a document.
        leg_length: drawn leg length (m).
        leg_rate: rate of the 3D leg poses (Hz).
        dt: control period (s), to decimate the leg poses.
        leg: "1dof" (:data:`PLOTTED`, one link) or "two-link" (:data:`PLOTTED_TWO_LINK`,
            thigh and shank drawn from ``assets/urdf/leg_two_link.urdf``).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        trial_id: str,
        meta: dict,
        leg_length: float = 0.43,
        leg_rate: float = 50.0,
        dt: float = 1e-3,
        leg: str = "1dof",
    ) -> None:
        if leg not in ("1dof", "two-link"):
            raise ValueError(f"leg = {leg!r}: must be '1dof' or 'two-link'")
        self.leg = leg
        self.plotted = PLOTTED_TWO_LINK if leg == "two-link" else PLOTTED
        self.geom = None
        if leg == "two-link":
            from console.web.two_link_view import read_leg_geometry

            self.geom = read_leg_geometry()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.trial_id = trial_id
        self.rec = rr.RecordingStream("mipexo", recording_id=trial_id)
        self.rec.save(str(self.path), default_blueprint=trial_blueprint(leg))
        self._lock = threading.Lock()
        self._pending: list[np.ndarray] = []
        self._every = max(1, int(round(1.0 / (leg_rate * dt))))
        self.kept = 0
        self.lost = 0
        self.holes = 0
        self.first_tick: int | None = None
        self.last_tick: int | None = None
        self.last_t = 0.0
        self.closed = False
        self.flushes = 0
        self.leg_length = float(leg_length)
        self._log_static(meta, leg_length)

    # -- static content ------------------------------------------------------
    def _log_static(self, meta: dict, L: float) -> None:
        rec = self.rec
        rec.log(ENTITY["info"], rr.TextDocument("```json\n" + json.dumps(meta, indent=2, default=str) + "\n```", media_type=rr.MediaType.MARKDOWN), static=True)
        for root, names in self.plotted.items():
            colors = [_COLORS.get(n.removesuffix("_hip").removesuffix("_knee"), (127, 127, 127)) for n in names]
            rec.log(f"/{root}", rr.SeriesLines(names=list(names), colors=colors), static=True)
        legs = ENTITY["legs"]
        rec.log(legs, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        strip = [[0.0, 0.0, 0.0], [0.0, 0.0, -L]]
        for name, color, radius in (("pilot", (150, 150, 150, 120), 0.012), ("exo", (31, 119, 180, 255), 0.02), ("pred", (255, 127, 14, 150), 0.01)):
            if self.geom is None:
                rec.log(f"{legs}/{name}", rr.LineStrips3D([strip], colors=[color], radii=[radius]), static=True)
            else:  # thigh in the hip frame, shank in the knee frame (nested transforms)
                g = self.geom
                rec.log(f"{legs}/{name}", rr.LineStrips3D([[[0.0, 0.0, 0.0], [0.0, 0.0, -g.thigh_length]]], colors=[color], radii=[radius]), static=True)
                rec.log(f"{legs}/{name}/knee", rr.LineStrips3D([[[0.0, 0.0, 0.0], [0.0, 0.0, -g.shank_length]]], colors=[color], radii=[radius]), static=True)
        rec.log(f"{legs}/hip", rr.Points3D([[0.0, 0.0, 0.0]], radii=[0.03], colors=[(60, 60, 60)]), static=True)

    # -- per-tick data ---------------------------------------------------------
    def add(self, records: np.ndarray, lost_before: int = 0) -> None:
        """Queue ring records of this trial; ``lost_before`` = records the ring reader lost just before them."""
        if len(records) == 0 and not lost_before:
            return
        with self._lock:
            if self.closed:
                return
            self.lost += int(lost_before)
            if len(records):
                ticks = records["tick"]
                if self.last_tick is not None:
                    gap = int(ticks[0]) - self.last_tick - 1
                    if gap > 0 and not lost_before:
                        self.holes += gap
                        self.lost += gap
                else:
                    self.first_tick = int(ticks[0])
                d = np.diff(ticks)
                inner = int(np.sum(d[d > 1] - 1)) if len(d) else 0
                self.holes += inner
                self.lost += inner
                self.last_tick = int(ticks[-1])
                self.last_t = float(records["t"][-1])
                self._pending.append(records)

    def flush(self) -> int:
        """Send queued records as columns; returns how many were sent."""
        with self._lock:
            if not self._pending or self.closed:
                return 0
            batch = np.concatenate(self._pending) if len(self._pending) > 1 else self._pending[0]
            self._pending = []
            self._send(batch)
            self.kept += len(batch)
            self.flushes += 1
            if self.flushes % 10 == 0:  # about once a second: on disk, so a killed console leaves a readable file
                self.rec.flush(timeout_sec=1.0)
            return len(batch)

    def _send(self, b: np.ndarray) -> None:
        rec = self.rec
        idx = [rr.TimeColumn("time", duration=b["t"]), rr.TimeColumn("tick", sequence=b["tick"])]
        n_rows = len(b)
        for root, names in self.plotted.items():  # one entity per plot, one instance per signal: ~2.5x smaller files
            y = np.stack([b[n] * 1e6 if n == "period_err" else b[n] for n in names], axis=1)
            rec.send_columns(f"/{root}", indexes=idx, columns=rr.Scalars.columns(scalars=y).partition([len(names)] * n_rows))
        # decimated leg poses and the interaction-torque arrow
        sel = (b["tick"] % self._every) == 0
        if np.any(sel):
            d = b[sel]
            didx = [rr.TimeColumn("time", duration=d["t"]), rr.TimeColumn("tick", sequence=d["tick"])]
            legs = ENTITY["legs"]
            if self.geom is not None:
                self._send_two_link_legs(d, didx)
                return
            for name, field in (("pilot", "theta_h"), ("exo", "theta"), ("pred", "theta_hat")):
                rec.send_columns(f"{legs}/{name}", indexes=didx, columns=rr.Transform3D.columns(quaternion=_quat_about_y(d[field])))
            # arrow at the exoskeleton's link, along +theta, length 0.02 m per N·m
            # (a rotation by +theta about +y takes (0, 0, -r) to (-r sin, 0, -r cos))
            r = 0.7 * self.leg_length
            th = np.nan_to_num(d["theta"])
            origins = np.stack([-r * np.sin(th), np.zeros_like(th), -r * np.cos(th)], axis=1)
            tang = np.stack([-np.cos(th), np.zeros_like(th), np.sin(th)], axis=1)
            vec = tang * (0.02 * np.nan_to_num(d["tau_h"]))[:, None]
            rec.send_columns(f"{legs}/tau_h", indexes=didx, columns=rr.Arrows3D.columns(origins=origins, vectors=vec, colors=np.tile([214, 39, 40, 255], (len(d), 1))))

    def _send_two_link_legs(self, d: np.ndarray, didx: list) -> None:
        """Hip rotation on ``/legs/<leg>``, knee offset and rotation on ``/legs/<leg>/knee`` (URDF axes)."""
        g = self.geom
        legs = ENTITY["legs"]
        n = len(d)
        knee_at = np.tile(np.asarray(g.knee_offset, dtype=float), (n, 1))
        for name, field in (("pilot", "theta_h"), ("exo", "theta"), ("pred", "theta_hat")):
            self.rec.send_columns(f"{legs}/{name}", indexes=didx, columns=rr.Transform3D.columns(quaternion=_quat_about_axis(g.hip_axis, d[f"{field}_hip"])))
            self.rec.send_columns(
                f"{legs}/{name}/knee",
                indexes=didx,
                columns=rr.Transform3D.columns(translation=knee_at, quaternion=_quat_about_axis(g.knee_axis, d[f"{field}_knee"])),
            )

    # -- events ----------------------------------------------------------------
    def log_text(self, text: str, *, t: float | None = None, level: str = "INFO", entity: str = "events") -> None:
        """A line in the recording's log at engine time ``t`` (default: the newest tick)."""
        with self._lock:
            if self.closed:
                return
            tt = self.last_t if t is None else t
            self.rec.send_columns(
                f"{ENTITY['log']}/{entity}",
                indexes=[rr.TimeColumn("time", duration=[tt])],
                columns=rr.TextLog.columns(text=[text], level=[level]),
            )

    def log_gain_changes(self, changes: Iterable, *, t: float | None = None) -> None:
        """Gain changes (GainChange-like: time, source, name, old, new) as log lines and gain series."""
        changes = list(changes)
        if not changes:
            return
        with self._lock:
            if self.closed:
                return
            tt = self.last_t if t is None else t
            for c in changes:
                self.rec.send_columns(
                    f"{ENTITY['gains']}/{c.name}",
                    indexes=[rr.TimeColumn("time", duration=[tt])],
                    columns=rr.Scalars.columns(scalars=[c.new]),
                )
            lines = [f"{c.source}: {c.name} {c.old:g} -> {c.new:g} (at {time.strftime('%H:%M:%S', time.localtime(c.time))})" for c in changes]
            self.rec.send_columns(
                f"{ENTITY['log']}/gains",
                indexes=[rr.TimeColumn("time", duration=[tt] * len(lines))],
                columns=rr.TextLog.columns(text=lines, level=["INFO"] * len(lines)),
            )

    def log_initial_gains(self, values: dict, *, t: float = 0.0) -> None:
        with self._lock:
            for k, v in values.items():
                self.rec.send_columns(
                    f"{ENTITY['gains']}/{k}", indexes=[rr.TimeColumn("time", duration=[t])], columns=rr.Scalars.columns(scalars=[float(v)])
                )

    # -- end -------------------------------------------------------------------
    def summary(self) -> dict:
        expected = (self.last_tick - self.first_tick + 1) if self.first_tick is not None else 0
        return {
            "file": str(self.path),
            "ticks_kept": self.kept + sum(len(p) for p in self._pending),
            "ticks_lost": self.lost - self.holes,
            "ticks_without_sample": self.holes,
            "first_tick": self.first_tick,
            "last_tick": self.last_tick,
            "coverage": (self.kept / expected) if expected else math.nan,
        }

    def close(self, note: str = "") -> dict:
        """Flush, write the summary (lost ticks included) and close the file."""
        self.flush()
        with self._lock:
            if self.closed:
                return self.summary()
            s = self.summary()
            text = (
                f"trial {self.trial_id} closed{': ' + note if note else ''}; ticks kept {s['ticks_kept']}, lost {s['ticks_lost']}"
                f", without a sample (the plant could not be read) {s['ticks_without_sample']}"
            )
            self.rec.send_columns(
                f"{ENTITY['log']}/recorder",
                indexes=[rr.TimeColumn("time", duration=[self.last_t])],
                columns=rr.TextLog.columns(text=[text], level=["WARN" if (s["ticks_lost"] or s["ticks_without_sample"]) else "INFO"]),
            )
            self.rec.log(f"{ENTITY['info']}/summary", rr.TextDocument(json.dumps(s, indent=2, default=str)), static=True)
            self.closed = True
            self.rec.flush()
            self.rec.disconnect()
        return s


# -- reading back -----------------------------------------------------------------
_FILE_HEADER = 12  # b"RRF2" + version (4) + options (4)
_MSG_HEADER = struct.Struct("<QQ")  # kind, payload length


def salvage_rrd(path: str | os.PathLike) -> tuple[Path, int]:
    """A readable version of a possibly truncated .rrd (a console killed mid-write).

    Walks the file's message frames; if the last one is incomplete, writes the
    complete prefix to ``<stem>.salvaged.rrd`` and returns that path.

    Returns:
        (readable path, bytes cut off).
    """
    p = Path(path)
    data = p.read_bytes()
    if len(data) < _FILE_HEADER or data[:4] != b"RRF2":
        raise ValueError(f"{p} is not an .rrd file")
    off = _FILE_HEADER
    n = len(data)
    while off + _MSG_HEADER.size <= n:
        kind, length = _MSG_HEADER.unpack_from(data, off)
        end = off + _MSG_HEADER.size + length
        if end > n:
            break
        off = end
        if kind == 0:  # end of stream (its payload is the footer; a fixed tail follows): complete
            return p, 0
    if off >= n:
        return p, 0
    out = p.with_name(p.stem + ".salvaged.rrd")
    out.write_bytes(data[:off])
    return out, n - off


def read_scalars(path: str | os.PathLike, entities: Iterable[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(tick, value) arrays per signal from an .rrd (salvaging a truncated file first).

    Args:
        entities: ``/<root>/<field>`` names, e.g. ``/angles/theta`` (see :data:`PLOTTED`),
            or any entity holding one scalar per row.
    """
    import warnings

    from rerun.chunk import RrdReader

    readable, _ = salvage_rrd(path)
    want = list(entities)
    where: dict[str, tuple[str, int]] = {}
    for e in want:
        root, _, field = e.rstrip("/").rpartition("/")
        names = PLOTTED.get(root.lstrip("/")) or PLOTTED_TWO_LINK.get(root.lstrip("/"))
        where[e] = (root, names.index(field)) if names and field in names else (e, 0)
    paths = {p for p, _ in where.values()}
    acc: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {e: [] for e in want}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer" on a file whose writer was killed
        for ch in RrdReader(str(readable)).stream():
            if ch.entity_path not in paths or ch.is_static:
                continue
            rb = ch.to_record_batch()
            names = rb.schema.names
            if "tick" not in names or "Scalars:scalars" not in names:
                continue
            ticks = np.asarray(rb.column(names.index("tick")).to_numpy(zero_copy_only=False)).astype(np.int64)
            rows = rb.column(names.index("Scalars:scalars")).to_pylist()
            for e, (p, k) in where.items():
                if p != ch.entity_path:
                    continue
                y = np.array([r[k] if r is not None and len(r) > k else np.nan for r in rows], dtype=float)
                acc[e].append((ticks, y))
    out = {}
    for e, parts in acc.items():
        if parts:
            t = np.concatenate([p[0] for p in parts])
            y = np.concatenate([p[1] for p in parts])
            o = np.argsort(t, kind="stable")
            out[e] = (t[o], y[o])
        else:
            out[e] = (np.zeros(0, np.int64), np.zeros(0))
    return out

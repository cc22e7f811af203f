"""Rerun recordings: one .rrd per trial, every tick kept, written in ``send_columns`` batches.

The console's pump thread hands each batch of ring records to
:meth:`TrialRecorder.add`; :meth:`TrialRecorder.flush` (every ~100 ms) hands the
batch to the file's writer thread (:class:`~console.recording._writer.RrdFileWriter`,
a bounded queue: it never blocks), which sends it as columns on the ``time``
(engine time, s) and ``tick`` timelines (:meth:`TrialRecorder._send`, the layout)
and writes the encoded bytes.  ``ticks_kept`` counts the ticks whose bytes are
in the file; ``ticks_lost`` every other tick of the trial (the ring lapped the
reader, the writer's queue was full, the disk was full); ticks for which the
engine published no sample (a plant read that raised: no state to record) are
``ticks_without_sample``.  All are logged and reported, never dropped silently.
A write error is reported once (``on_failure``), the file is cut back to its last
whole message (readable), and control goes on.  The 3D legs and the torque arrow
are logged at ``leg_rate`` Hz (decimated; the plots keep every tick).

Library code: takes and owns an explicit ``RecordingStream``; no global one.
Threading: every public method may be called from any thread (one lock); none waits on the disk
except :meth:`TrialRecorder.close`, at most ``timeout`` seconds.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import rerun as rr

from ._writer import RrdFileWriter
from .blueprint import ENTITY, PLOTTED, plotted_for, trial_blueprint

__all__ = ["TrialRecorder", "salvage_rrd", "read_scalars", "PLOTTED", "PLOTTED_TWO_LINK"]

PLOTTED_TWO_LINK = plotted_for(("hip", "knee"))
"""What a two-link trial records every tick instead of :data:`PLOTTED` (:func:`console.recording.blueprint.plotted_for`)."""

_COLORS = {
    "theta_h": (120, 120, 120),
    "theta": (31, 119, 180),
    "theta_hat": (255, 127, 14),
    "tau_h": (214, 39, 40),
    "tau_hat_h": (255, 127, 14),
    "tau_c": (44, 160, 44),
    "tau_cmd": (31, 119, 180),
}


def _field_of(name: str, joints: tuple[str, ...]) -> str:
    """``tau_h_left_hip`` -> ``tau_h`` (the colour key of a per-joint column)."""
    for j in joints:
        if name.endswith("_" + j):
            return name[: -len(j) - 1]
    return name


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
        leg: a leg of the registry (``sim.legs``): its joint names give the layout
            (:func:`~console.recording.blueprint.plotted_for`), its URDF the drawn
            chains (thigh and shank per chain); the 1-DOF leg is one link.
        on_failure: ``on_failure(reason)`` once, from the writer thread, when the file cannot be
            written (disk full, I/O error); must not block.
        max_batches: bound of the writer's queue (batches, one per :meth:`flush`).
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
        on_failure: Callable[[str], None] | None = None,
        max_batches: int = 64,
    ) -> None:
        from sim.legs import leg_spec

        desc = leg_spec(leg)
        self.leg = leg
        self.joints = desc.joints
        self.plotted = plotted_for(desc.joints)
        self.chains: list = []  # [(entity root, geometry, joint names)] of a walking leg
        if desc.n_joints > 1:
            from backend.assets import asset_path
            from console.web.legs_view import read_chains

            for k, (pre, g) in enumerate(read_chains(asset_path("urdf", desc.urdf))):
                self.chains.append((pre.rstrip("_"), g, desc.joints[2 * k : 2 * k + 2]))
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.trial_id = trial_id
        self.rec = rr.RecordingStream("mipexo", recording_id=trial_id)
        stream = self.rec.binary_stream()  # encoded in memory; the writer thread moves it to the file
        self.rec.send_blueprint(trial_blueprint(leg, desc.joints), make_active=False, make_default=True)
        self._lock = threading.Lock()
        self._pending: list[np.ndarray] = []
        self.complete: bool | None = None
        """After :meth:`close`: True if the file was closed within its timeout."""
        self._every = max(1, int(round(1.0 / (leg_rate * dt))))
        self.lost = 0
        self.holes = 0
        self.first_tick: int | None = None
        self.last_tick: int | None = None
        self.last_t = 0.0
        self.closed = False
        self.leg_length = float(leg_length)
        self._log_static(meta, leg_length)
        self.writer = RrdFileWriter(self.path, stream, encode=self._send, on_failure=on_failure, max_batches=max_batches)

    @property
    def kept(self) -> int:
        """Ticks whose bytes are in the file."""
        return self.writer.kept

    @property
    def failed(self) -> str | None:
        """Why the file could not be written (None while it can)."""
        return self.writer.error

    # -- static content ------------------------------------------------------
    def _log_static(self, meta: dict, L: float) -> None:
        rec = self.rec
        rec.log(ENTITY["info"], rr.TextDocument("```json\n" + json.dumps(meta, indent=2, default=str) + "\n```", media_type=rr.MediaType.MARKDOWN), static=True)
        for root, names in self.plotted.items():
            colors = [_COLORS.get(_field_of(n, self.joints), (127, 127, 127)) for n in names]
            rec.log(f"/{root}", rr.SeriesLines(names=list(names), colors=colors), static=True)
        legs = ENTITY["legs"]
        rec.log(legs, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        strip = [[0.0, 0.0, 0.0], [0.0, 0.0, -L]]
        for name, color, radius in (("pilot", (150, 150, 150, 120), 0.012), ("exo", (31, 119, 180, 255), 0.02), ("pred", (255, 127, 14, 150), 0.01)):
            if not self.chains:
                rec.log(f"{legs}/{name}", rr.LineStrips3D([strip], colors=[color], radii=[radius]), static=True)
            for side, g, _ in self.chains:  # thigh in the hip frame, shank in the knee frame (nested transforms)
                root = f"{legs}/{side}/{name}" if side else f"{legs}/{name}"
                rec.log(root, rr.LineStrips3D([[[0.0, 0.0, 0.0], [0.0, 0.0, -g.thigh_length]]], colors=[color], radii=[radius]), static=True)
                rec.log(f"{root}/knee", rr.LineStrips3D([[[0.0, 0.0, 0.0], [0.0, 0.0, -g.shank_length]]], colors=[color], radii=[radius]), static=True)
        for side, g, _ in self.chains:
            if side:
                rec.log(f"{legs}/{side}", rr.Transform3D(translation=g.hip_origin), static=True)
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
        """Hand the queued records to the writer thread (never blocks); returns how many were handed over.

        The writer fsyncs about once a second, so a killed console leaves a readable file.
        """
        with self._lock:
            if not self._pending or self.closed:
                return 0
            batch = np.concatenate(self._pending) if len(self._pending) > 1 else self._pending[0]
            self._pending = []
        return len(batch) if self.writer.submit(batch) else 0

    def _send(self, b: np.ndarray) -> None:
        """The layout of one batch of ticks (called in the writer thread)."""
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
            if self.chains:
                self._send_chain_legs(d, didx)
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

    def _send_chain_legs(self, d: np.ndarray, didx: list) -> None:
        """Per chain: hip rotation on ``/legs[/<side>]/<leg>``, knee offset and rotation on ``.../knee`` (URDF axes)."""
        legs = ENTITY["legs"]
        n = len(d)
        for side, g, (hip, knee) in self.chains:
            knee_at = np.tile(np.asarray(g.knee_offset, dtype=float), (n, 1))
            for name, field in (("pilot", "theta_h"), ("exo", "theta"), ("pred", "theta_hat")):
                root = f"{legs}/{side}/{name}" if side else f"{legs}/{name}"
                self.rec.send_columns(root, indexes=didx, columns=rr.Transform3D.columns(quaternion=_quat_about_axis(g.hip_axis, d[f"{field}_{hip}"])))
                self.rec.send_columns(
                    f"{root}/knee",
                    indexes=didx,
                    columns=rr.Transform3D.columns(translation=knee_at, quaternion=_quat_about_axis(g.knee_axis, d[f"{field}_{knee}"])),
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
        w = self.writer
        expected = (self.last_tick - self.first_tick + 1) if self.first_tick is not None else 0
        kept = w.kept
        queued = w.queued + sum(len(p) for p in self._pending)
        return {
            "file": str(self.path),
            "ticks_kept": kept,
            "ticks_lost": self.lost - self.holes + w.lost,
            "ticks_queued": queued,
            "ticks_without_sample": self.holes,
            "first_tick": self.first_tick,
            "last_tick": self.last_tick,
            "coverage": (kept / expected) if expected else math.nan,
            "bytes": w.bytes,
            "failed": w.error,
        }

    def close(self, note: str = "", *, timeout: float = 10.0) -> dict:
        """Hand over what is queued, write the summary (lost ticks included) and close the file.

        Waits at most ``timeout`` seconds for the disk (the console's Stop gives it
        0.6 s); ticks not written by then are counted lost in the summary returned
        (``complete`` False) -- the writer still finishes them in the background.
        """
        self.flush()
        with self._lock:
            if self.closed:
                return {**self.summary(), "complete": self.complete}
            self.closed = True
        self.complete = self.writer.close(lambda: self._log_closing(note), timeout=timeout)
        s = self.summary()
        if not self.complete:  # what has not reached the file by now is not kept
            s["ticks_lost"] += s["ticks_queued"]
        s["complete"] = self.complete
        return s

    def _log_closing(self, note: str) -> None:
        """The closing line and the summary document (writer thread, after the last batch)."""
        s = self.summary()
        failed = f"; recording failed: {s['failed']}" if s["failed"] else ""
        text = (
            f"trial {self.trial_id} closed{': ' + note if note else ''}; ticks kept {s['ticks_kept']}, lost {s['ticks_lost']}"
            f", without a sample (the plant could not be read) {s['ticks_without_sample']}{failed}"
        )
        bad = s["ticks_lost"] or s["ticks_without_sample"] or s["failed"]
        self.rec.send_columns(
            f"{ENTITY['log']}/recorder",
            indexes=[rr.TimeColumn("time", duration=[self.last_t])],
            columns=rr.TextLog.columns(text=[text], level=["WARN" if bad else "INFO"]),
        )
        self.rec.log(f"{ENTITY['info']}/summary", rr.TextDocument(json.dumps(s, indent=2, default=str)), static=True)


from .replay import read_scalars, salvage_rrd  # noqa: E402  (re-exported)

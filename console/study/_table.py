"""``DIR/results.parquet``: one row per point, written atomically as points finish.

Columns (a contract; extend, never rename):

- one column per [grid]/[random] key, under its own name (``controller``,
  ``model_error``, ``gains.k_s``, ...);
- ``seed`` (int64), ``point_id`` (string, content hash of the point);
- the figures of ``reproduce``: ``rmse``, ``mae``, ``mse``, ``nmse``, ``rmse_steady`` (rad),
  ``tau_h_rms``, ``tau_h_rms_steady``, ``tau_h_peak`` (N·m), ``fault`` (the safety fault's name,
  null: none),
  ``saturated_ticks``, ``n_cycles``;
- per gait cycle (lists): ``cycle_start`` (s), ``cycle_rmse`` (rad), ``cycle_tau_h_peak``,
  ``cycle_tau_h_rms`` (N·m);
- ``error`` (null when the point ran, else the exception's text);
- ``wall_s`` (wall-clock seconds of the trial on its worker: the only column
  that differs between two runs of the same spec);
- the rest of the point's configuration, for each of these not varied (so every row
  describes itself): ``leg``, ``duration`` (s), ``rate`` (Hz), ``controller``,
  ``model_error``, ``pilot``, ``preset``, ``predictor``, ``accel``, ``speed`` (m/s),
  ``overrides`` (the point's ``--set`` items, space-separated);
- provenance: ``mipexo_version``, ``git_rev``.

The file is rewritten whole (to a temporary file, then renamed) at most every
``flush_s`` seconds, so at any moment it is a valid table of the points
finished so far: Ctrl-C or a killed driver loses at most the last ``flush_s``.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ._trial import CYCLE_COLUMNS, METRIC_COLUMNS

__all__ = ["ResultsTable", "provenance", "schema_for", "FIXED_COLUMNS", "CONFIG_COLUMNS", "COMPARED_EXCLUDED"]

_INT_METRICS = ("saturated_ticks", "n_cycles")
CONFIG_COLUMNS: dict[str, tuple[pa.DataType, type]] = {
    "leg": (pa.string(), str), "duration": (pa.float64(), float), "rate": (pa.float64(), float),
    "controller": (pa.string(), str), "model_error": (pa.float64(), float), "pilot": (pa.string(), str),
    "preset": (pa.string(), str), "predictor": (pa.string(), str), "accel": (pa.string(), str),
    "speed": (pa.float64(), float), "overrides": (pa.string(), str),
}
"""A point's configuration columns (type in the table, conversion), written when not varied."""
FIXED_COLUMNS = ("seed", "point_id", *METRIC_COLUMNS, *CYCLE_COLUMNS, "error", "wall_s", "mipexo_version", "git_rev")
"""Columns that are never a study's axis."""
COMPARED_EXCLUDED = ("wall_s",)
"""Columns that may differ between two runs of the same spec (wall-clock data)."""


def _arrow_type(values: list) -> pa.DataType:
    if all(isinstance(v, bool) for v in values):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return pa.float64()
    return pa.string()


def schema_for(axes: dict[str, list]) -> pa.Schema:
    """The table's schema for a study whose varied keys take ``axes`` values."""
    fields = [pa.field(k, _arrow_type(v)) for k, v in axes.items()]
    fields += [pa.field("seed", pa.int64()), pa.field("point_id", pa.string())]
    fields += [pa.field(m, pa.string() if m == "fault" else pa.int64() if m in _INT_METRICS else pa.float64()) for m in METRIC_COLUMNS]
    fields += [pa.field(c, pa.list_(pa.float64())) for c in CYCLE_COLUMNS]
    fields += [pa.field("error", pa.string()), pa.field("wall_s", pa.float64())]
    fields += [pa.field(k, t) for k, (t, _) in CONFIG_COLUMNS.items() if k not in axes]
    fields += [pa.field(k, pa.string()) for k in ("mipexo_version", "git_rev")]
    return pa.schema(fields)


def provenance() -> dict[str, str]:
    """mipexo's version and the git revision of the code that ran (``+dirty`` with local changes)."""
    try:
        from importlib.metadata import version

        ver = version("mipexo")
    except Exception:  # not installed: a source checkout
        ver = "unknown"
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True, text=True, timeout=5).stdout.strip()
        rev = (rev + ("+dirty" if dirty else "")) if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        rev = "unknown"
    return {"mipexo_version": ver, "git_rev": rev}


class ResultsTable:
    """The rows of one study folder; ``add`` rows, ``flush`` to ``path`` atomically.

    Args:
        path: the Parquet file (``DIR/results.parquet``).
        schema: from :func:`schema_for`.
        order: point_ids in the spec's order (rows are written in that order).
        flush_s: rewrite the file at most this often (seconds) from ``add``.
    """

    def __init__(self, path: Path, schema: pa.Schema, *, order: list[str], flush_s: float = 1.0) -> None:
        self.path = Path(path)
        self.schema = schema
        self._rank = {pid: i for i, pid in enumerate(order)}
        self._rows: dict[str, dict[str, Any]] = {}
        self._flush_s = flush_s
        self._last = 0.0
        self._dirty = False

    def load(self) -> set[str]:
        """Read rows already in the file; returns the ids of points that ran without error."""
        if not self.path.exists():
            return set()
        old = pq.read_table(self.path)
        for row in old.to_pylist():
            self._rows[row["point_id"]] = row
        return {pid for pid, r in self._rows.items() if r.get("error") is None}

    def add(self, row: dict[str, Any]) -> None:
        self._rows[row["point_id"]] = row
        self._dirty = True
        if time.monotonic() - self._last >= self._flush_s:
            self.flush()

    def __len__(self) -> int:
        return len(self._rows)

    def flush(self) -> None:
        """Write every row to a temporary file beside ``path`` and rename it over ``path``."""
        self._last = time.monotonic()
        if not self._dirty and self.path.exists():
            return
        n = len(self._rank)
        rows = sorted(self._rows.values(), key=lambda r: self._rank.get(r["point_id"], n))
        names = self.schema.names
        cols = {k: [r.get(k) for r in rows] for k in names}
        table = pa.Table.from_pydict(cols, schema=self.schema)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + f".tmp{os.getpid()}")
        pq.write_table(table, tmp)
        os.replace(tmp, self.path)
        self._dirty = False

"""Reading recordings back: salvage a truncated .rrd, read per-tick scalars by entity name."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np

from .blueprint import plotted_for

__all__ = ["salvage_rrd", "read_scalars"]


def _all_layouts() -> dict[str, list[tuple[str, ...]]]:
    from sim.legs import LEGS

    out: dict[str, list[tuple[str, ...]]] = {}
    for spec in LEGS.values():
        for root, names in plotted_for(spec.joints).items():
            if names not in out.setdefault(root, []):
                out[root].append(names)
    return out


_LAYOUTS = _all_layouts()
"""Every entity root of every leg's layout -> the field tuples recorded there (for :func:`read_scalars`)."""


def _index(root: str, field: str) -> int | None:
    for names in _LAYOUTS.get(root, ()):
        if field in names:
            return names.index(field)
    return None


# -- reading back -----------------------------------------------------------------
from ._writer import salvage_rrd  # noqa: E402  (one salvage for the writer and the readers)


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
        k = _index(root.lstrip("/"), field)
        where[e] = (root, k) if k is not None else (e, 0)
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

"""Offline runs in the catalogue: ``mipexo simulate|reproduce --catalog PATH`` file their trials (origin ``simulate``, ``reproduce``).

The row is written once, finished (status ``done``), with the run's own metrics
(:func:`sim.scenarios.metrics` of the simulated ticks) and its files (CSV, JSON
sidecar, .rrd) with sizes and sha256, so one catalogue holds a lab's live and
simulated evidence.
"""

from __future__ import annotations

import os
import secrets
import time
from pathlib import Path

from ._store import Catalog

__all__ = ["file_offline_trial"]


def file_offline_trial(
    path: str | os.PathLike,
    *,
    origin: str,
    controller: str,
    pilot: str,
    predictor: str,
    leg: str,
    rate: float,
    ticks: int,
    gains: dict,
    metrics: dict,
    files: dict[str, str | os.PathLike],
    fault: str | None = None,
    meta: dict | None = None,
) -> str:
    """File one finished offline trial; returns its id (``<time>-<origin>-<controller>-<random>``).

    Args:
        files: kind -> path (kinds of :data:`console.catalog._schema.FILE_KINDS`; ``other`` for CSV/JSON).
    """
    now = time.time()
    tid = f"{time.strftime('%Y%m%d-%H%M%S', time.localtime(now))}-{origin}-{controller}-{secrets.token_hex(3)}"
    with Catalog(path) as cat:
        cat.begin_trial(
            tid,
            status="done",
            origin=origin,
            plant="sim",
            leg=leg,
            controller=controller,
            controllers=[controller],
            predictor=predictor,
            pilot=pilot,
            rate=rate,
            started=now,
            stopped=now,
            duration=ticks / rate,
            ticks=ticks,
            stop_reason=f"fault {fault}" if fault else "end of run",
            gains_start=gains,
            gains_end=gains,
            metrics=metrics,
            rmse=metrics.get("rmse"),
            tau_h_rms=metrics.get("tau_h_rms"),
            tau_h_peak=metrics.get("tau_h_peak"),
            meta=meta or {},
        )
        for kind, p in files.items():
            if p and Path(p).is_file():
                cat.add_file(tid, "rrd" if kind == "rrd" else "other", p)
    return tid

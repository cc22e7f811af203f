"""Run a study's points on Dask distributed and stream the rows to ``DIR/results.parquet``.

Threading contract: the driver (this process) only submits points and writes
the table; each point runs in a worker *process* with one thread
(``threads_per_worker=1``), so one point owns one core and the GIL is never shared.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

from ._spec import StudySpec
from ._table import CONFIG_COLUMNS, ResultsTable, provenance, schema_for
from ._trial import CYCLE_COLUMNS, METRIC_COLUMNS, run_point

__all__ = ["evaluate", "evaluate_batch", "local_client", "run_study", "StudyResult", "Progress"]


def evaluate(point: dict[str, Any]) -> dict[str, Any]:
    """The Dask task: one point -> its row (metrics, or ``error`` set; never raises)."""
    t0 = time.perf_counter()
    try:
        out = run_point(point["config"])
        out["error"] = None
    except Exception as exc:  # a failing point is recorded, never stops the study
        return error_row(point, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
    return _row(point, out)


def evaluate_batch(points: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The Dask task: several points, one after the other (see ``run_study``'s ``batch``)."""
    return [evaluate(p) for p in points]


def error_row(point: dict[str, Any], error: str, wall_s: float = 0.0) -> dict[str, Any]:
    """The row of a point that did not run: no figures, ``error`` set."""
    out: dict[str, Any] = {m: None for m in (*METRIC_COLUMNS, *CYCLE_COLUMNS)}
    out.update(error=error, wall_s=wall_s)
    return _row(point, out)


def _row(point: dict[str, Any], out: dict[str, Any]) -> dict[str, Any]:
    row = dict(point["params"])
    row.update(out)
    cfg = point["config"]
    row.update(seed=point["seed"], point_id=point["point_id"])
    for k, (_, conv) in CONFIG_COLUMNS.items():
        if k not in row:
            row[k] = " ".join(cfg["set"]) if k == "overrides" else conv(cfg[k])
    return row


@contextlib.contextmanager
def local_client(*, scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A Dask ``Client``: to ``scheduler`` (``tcp://HOST:8786``), or to a loopback LocalCluster.

    The LocalCluster listens on 127.0.0.1 only (its HTTP server on a free loopback port), and runs
    ``workers`` processes (default: one per core) of one thread each.
    """
    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    with LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",  # the scheduler's HTTP server, on loopback and a free port
        silence_logs=40,  # logging.ERROR
    ) as cluster, Client(cluster) as client:
        yield client


class Progress:
    """A one-line progress bar with ETA on stderr (a line per 10 % when stderr is not a terminal)."""

    def __init__(self, total: int, *, stream=None) -> None:
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self._tty = getattr(self.stream, "isatty", lambda: False)()
        self._next_line = 0.1

    def step(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        frac = self.done / max(1, self.total)
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else float("nan")
        text = f"[{'#' * int(30 * frac):<30}] {self.done}/{self.total} points, {self.failed} failed, {el:6.1f} s, ETA {eta:6.1f} s"
        if self._tty:
            print("\r" + text, end="", file=self.stream, flush=True)
        elif frac >= self._next_line or self.done == self.total:
            print(text, file=self.stream, flush=True)
            self._next_line = frac + 0.1

    def close(self) -> None:
        if self._tty:
            print(file=self.stream)


@dataclass
class StudyResult:
    """What a sweep did."""

    path: Path
    total: int
    """Points in the spec."""
    skipped: int
    """Already in the table (``--resume``)."""
    ran: int
    failed: int
    interrupted: bool
    wall_s: float


def run_study(
    spec: StudySpec,
    out: str | Path,
    *,
    client: Any | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    progress: Callable[[int, bool], None] | None = None,
    flush_s: float = 1.0,
    batch: int | None = None,
) -> StudyResult:
    """Run every point of ``spec`` not yet done into ``out/results.parquet``.

    Args:
        client: an existing Dask client (else one is made from ``scheduler``/``workers``).
        resume: keep the rows already in the table and run only the points whose
            ``point_id`` has no error-free row; without it an existing table is replaced.
        progress: called with (points done, whether that point failed).
        flush_s: rewrite the table at most this often.
        batch: points per Dask task (default: enough tasks for 8 per worker, at most
            16 points each), so the scheduler's cost per task is shared by short points.

    Ctrl-C (KeyboardInterrupt) cancels the points in flight, writes the finished
    rows and returns with ``interrupted=True``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    points = spec.points()
    table = ResultsTable(out / "results.parquet", schema_for(spec.axes), order=[p["point_id"] for p in points], flush_s=flush_s)
    done = table.load() if resume else set()
    todo = [p for p in points if p["point_id"] not in done]
    prov = provenance()
    ran = failed = 0
    interrupted = False
    with contextlib.ExitStack() as stack:
        if client is None and todo:
            client = stack.enter_context(local_client(scheduler=scheduler, workers=workers))
        futures = []
        try:
            if todo:
                from distributed import as_completed

                n_workers = max(1, len(client.scheduler_info().get("workers", {})))
                size = batch or min(16, max(1, len(todo) // (8 * n_workers)))
                chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
                futures = client.map(evaluate_batch, chunks, pure=False)
                by_key = {f.key: c for f, c in zip(futures, chunks)}
                for fut in as_completed(futures):
                    for row in _result(fut, by_key[fut.key]):
                        row.update(prov)
                        table.add(row)
                        ran += 1
                        bad = row["error"] is not None
                        failed += int(bad)
                        if progress:
                            progress(ran, bad)
        except KeyboardInterrupt:
            interrupted = True
            for f in futures:
                f.cancel()
        finally:
            table.flush()
    return StudyResult(out / "results.parquet", len(points), len(points) - len(todo), ran, failed, interrupted, time.perf_counter() - t0)


def _result(fut, chunk: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of a finished task; a worker that died still gives rows with ``error``."""
    if fut.status != "error":
        return fut.result()
    exc = fut.exception()
    why = "worker failed: " + "".join(traceback.format_exception_only(type(exc), exc)).strip()
    return [error_row(p, why) for p in chunk]

"""The catalogue beside a live console: runtime events -> catalogue rows, in a writer thread.

:func:`attach` opens the catalogue (reporting, not raising, when it cannot),
marks the trials a dead console left ``running`` as ``interrupted`` (their
recordings salvaged and their metrics computed from what reached the disk),
and subscribes a :class:`CatalogLink` to the runtime's events.  The
subscriber only copies what it needs and queues it; one writer thread does
the SQLite work and the .rrd read-back at stop, so nothing in the engine
process, the pump thread or a slider callback waits for the disk.  A locked
catalogue is retried (the writes wait in the queue); a broken one is reported
as a ``catalog`` event and its writes are counted as dropped -- the trial and
its recording go on.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from pathlib import Path
from typing import Any, Callable

from ._store import Catalog, CatalogError

__all__ = ["CatalogLink", "attach", "recover_interrupted", "process_start"]


def process_start(pid: int) -> int | None:
    """The start time of process ``pid`` (clock ticks since boot, /proc), None where unknown or gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read().decode(errors="replace")
        return int(stat.rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def _alive(pid: int | None, started: int | None) -> bool:
    if not pid:
        return False
    now = process_start(int(pid))
    if now is None:
        try:
            os.kill(int(pid), 0)
        except (ProcessLookupError, PermissionError):
            return False
        return started is None
    return started is None or now == started


def _finalise_files(cat: Catalog, trial_id: str) -> tuple[list[Path], list[Any]]:
    """Refresh sizes and sha256 of a trial's files; returns (.rrd paths present, salvaged)."""
    rrds = []
    for f in cat.files(trial_id):
        p = Path(f["path"])
        if p.is_file():
            cat.add_file(trial_id, f["kind"], p)
            if f["kind"] == "rrd":
                rrds.append(p)
    return rrds, []


def _metrics_of(cat: Catalog, trial_id: str, rrds: list[Path]) -> tuple[dict | None, str | None]:
    from ._rrd import read_trial, trial_metrics

    if not rrds:
        return None, None
    try:
        data = read_trial(rrds)
    except (OSError, ValueError) as exc:
        return None, f"recording unreadable: {exc}"
    for readable, cut in data.salvaged:
        cat.add_file(trial_id, "rrd_salvaged", readable)
    return trial_metrics(data), None


def _metric_columns(m: dict | None) -> dict:
    m = m or {}
    return {"metrics": m, "rmse": m.get("rmse"), "tau_h_rms": m.get("tau_h_rms"), "tau_h_peak": m.get("tau_h_peak")}


def recover_interrupted(cat: Catalog, *, me: int | None = None) -> list[str]:
    """Mark trials whose console died ``interrupted``; salvage and measure their recordings.

    A ``running`` trial whose console process (pid and start time) still lives is left alone.

    Returns:
        The ids marked interrupted.
    """
    me = os.getpid() if me is None else me
    out = []
    for t in cat.running_trials():
        if t.get("console_pid") == me or _alive(t.get("console_pid"), t.get("console_start")):
            continue
        rrds, _ = _finalise_files(cat, t["id"])
        m, err = _metrics_of(cat, t["id"], rrds)
        last = max((p.stat().st_mtime for p in rrds), default=None)
        duration = (m or {}).get("duration")
        cat.update_trial(
            t["id"],
            status="interrupted",
            stopped=last,
            duration=duration,
            ticks=(m or {}).get("ticks"),
            stop_reason="console died" + (f"; {err}" if err else ""),
            **_metric_columns(m),
        )
        out.append(t["id"])
    return out


class _Sync(threading.Event):
    """A marker in the write queue: set when the writer reaches it."""


class CatalogLink:
    """One console's catalogue: subscribes to the runtime, writes in its own thread.

    Args:
        runtime: the console :class:`~console.live.runtime.Runtime` (events, gains, trials).
        catalog: the open catalogue, or None when it could not be opened (``error`` says why).
        error: why there is no catalogue.
    """

    def __init__(self, runtime, catalog: Catalog | None, *, error: str | None = None) -> None:
        self.runtime = runtime
        self.catalog = catalog
        self.error = error
        self.recovered: list[str] = []
        self.active_session: int | None = None
        """Session of the next trials (set through ``POST /api/sessions`` or :meth:`use_session`)."""
        self.current: dict | None = None
        """The running trial as filed: id, predictor_start, warm_start_from, gain_preset."""
        self.last: dict | None = None
        self.dropped = 0
        """Writes given up (no catalogue, or a catalogue that broke)."""
        self.viewer = None
        self._q: queue.Queue = queue.Queue()
        self._cache: dict = {}
        self._cache_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._marks: list[dict] = []
        self._faults: list[dict] = []
        self._modes: list[str] = []

    # -- lifecycle ---------------------------------------------------------------
    def start(self) -> "CatalogLink":
        if self.catalog is not None:
            try:
                self.recovered = recover_interrupted(self.catalog)
            except CatalogError as exc:
                self._broken(exc)
        self.runtime.subscribe(self._on_event)
        self._thread = threading.Thread(target=self._work, name="mipexo-catalog", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout: float = 60.0) -> None:
        self.runtime.unsubscribe(self._on_event)
        self.sync(timeout)
        self._q.put(None)
        if self._thread is not None:
            self._thread.join(timeout)
        if self.viewer is not None:
            self.viewer.stop()
        if self.catalog is not None:
            self.catalog.close()

    def sync(self, timeout: float = 10.0) -> bool:
        """Wait until every queued write is done; False on timeout."""
        if self._thread is None or not self._thread.is_alive():
            return self._q.empty()
        done = _Sync()
        self._q.put(done)
        return done.wait(timeout)

    def status(self) -> dict:
        cat = self.catalog
        return {
            "ok": cat is not None and self.error is None,
            "path": str(cat.path) if cat is not None else None,
            "error": self.error,
            "schema_version": cat.version if cat is not None else None,
            "active_session": self.active_session,
            "current": self.current,
            "recovered": self.recovered,
            "dropped_writes": self.dropped,
            "queued": self._q.qsize(),
        }

    def data(self, trial_id: str):
        """The trial's recorded data (:class:`~console.catalog.TrialData`, cached by file and mtime), None without a recording."""
        from ._rrd import read_trial

        paths = [Path(f["path"]) for f in self.catalog.files(trial_id) if f["kind"] == "rrd" and Path(f["path"]).is_file()]
        if not paths:
            return None
        key = tuple((str(p), p.stat().st_mtime_ns) for p in paths)
        with self._cache_lock:
            hit = self._cache.get(key)
        if hit is None:
            hit = read_trial(paths)
            with self._cache_lock:
                self._cache[key] = hit
                while len(self._cache) > 6:
                    self._cache.pop(next(iter(self._cache)))
        return hit

    def web_viewer(self):
        """The console's Rerun web viewer (:class:`~console.catalog._viewer.WebViewer`), created on first use."""
        from ._viewer import WebViewer

        with self._cache_lock:
            if self.viewer is None:
                self.viewer = WebViewer()
            return self.viewer

    def use_session(self, session_id: int | None) -> None:
        if session_id is not None and self.catalog is not None:
            self.catalog.session(session_id)  # KeyError if unknown
        self.active_session = session_id

    # -- writer ------------------------------------------------------------------
    def submit(self, fn: Callable[[Catalog], Any]) -> None:
        """Queue ``fn(catalog)`` for the writer thread."""
        self._q.put(fn)

    def _broken(self, exc: Exception) -> None:
        first = self.error is None
        self.error = str(exc)
        if first:
            self.runtime.notify("catalog", "catalog", f"catalogue error, trials are recorded but not filed: {exc}")

    def _work(self) -> None:
        while True:
            fn = self._q.get()
            if fn is None:
                return
            if isinstance(fn, _Sync):
                fn.set()
                continue
            if self.catalog is None:
                self.dropped += 1
                continue
            deadline = time.monotonic() + 60.0
            while True:
                try:
                    fn(self.catalog)
                    if self.error and "locked" in self.error:
                        self.error = None
                        self.runtime.notify("catalog", "catalog", "catalogue writable again")
                    break
                except CatalogError as exc:
                    self._broken(exc)
                    if "locked" in exc.reason and time.monotonic() < deadline:
                        time.sleep(0.5)
                        continue
                    self.dropped += 1
                    break
                except Exception as exc:  # one bad write (a bug, a constraint) must not end the writer
                    self.dropped += 1
                    self.runtime.notify("catalog", "catalog", f"catalogue write failed: {type(exc).__name__}: {exc}")
                    break

    # -- events (any thread: copy and queue, never block) ------------------------
    def _on_event(self, ev) -> None:
        rt = self.runtime
        if ev.kind == "trial" and "summary" not in ev.data:
            self._trial_started(ev, rt.trial or {})
        elif ev.kind == "trial":
            self._trial_stopped(ev, dict(rt.last_trial or {}))
        elif self.current is None:
            return
        elif ev.kind in ("gain", "sim"):
            tid, store = self.current["id"], "gains" if ev.kind == "gain" else "sim"
            changes = list(ev.data.get("changes", []))
            self.submit(lambda c: c.add_gain_changes(tid, changes, store=store))
        elif ev.kind in ("mark", "fault", "controller", "record"):
            tid = self.current["id"]
            row = {"time": ev.time, "kind": ev.kind, "source": ev.source, "text": ev.text, "t": ev.data.get("t")}
            if ev.kind == "mark":
                self._marks.append(row)
            elif ev.kind == "fault":
                self._faults.append(row)
            elif ev.kind == "controller":
                self._modes.append(ev.data.get("new"))
            self.submit(lambda c: c.add_event(tid, time_=row["time"], kind=row["kind"], source=row["source"], text=row["text"], t=row["t"]))

    def _trial_started(self, ev, trial: dict) -> None:
        from ._warm import gain_preset_of

        rt = self.runtime
        tid = trial.get("id") or ev.data.get("id")
        gains = rt.gains.current.to_dict()
        fields = {
            "session_id": self.active_session,
            "number": trial.get("number"),
            "leg": trial.get("leg"),
            "preset": trial.get("preset"),
            "plant": trial.get("plant"),
            "controller": trial.get("controller"),
            "controllers": [trial.get("controller")],
            "predictor": trial.get("predictor"),
            "pilot": trial.get("pilot"),
            "rate": trial.get("rate"),
            "started": trial.get("started", ev.time),
            "gains_start": gains,
            "sim": rt.sim.current.to_dict(),
            "predictor_start": trial.get("predictor_start", "cold"),
            "warm_start_from": trial.get("warm_start_from"),
            "console_pid": os.getpid(),
            "console_start": process_start(os.getpid()),
            "recording": trial.get("recording"),
            "meta": {"source": ev.source, "recordings": str(Path(rt.recordings).resolve())},
        }
        self._marks, self._faults, self._modes = [], [], [trial.get("controller")]
        self.current = {"id": tid, "predictor_start": fields["predictor_start"], "warm_start_from": fields["warm_start_from"], "gain_preset": None}
        files = [("rrd", Path(rt.recordings) / f"{stem}.rrd") for stem in trial.get("recordings", [])]
        cur = self.current

        def write(c: Catalog) -> None:
            cur["gain_preset"] = gain_preset_of(c, gains, subject=self._subject_of(c))
            c.begin_trial(tid, gain_preset=cur["gain_preset"], **fields)
            for kind, p in files:
                c.add_file(tid, kind, p, digest=False)

        self.submit(write)

    def _subject_of(self, c: Catalog) -> int | None:
        if self.active_session is None:
            return None
        return c.session(self.active_session).get("subject_id")

    def _trial_stopped(self, ev, trial: dict) -> None:
        rt = self.runtime
        tid = trial.get("id") or ev.data.get("id")
        ticks = trial.get("ticks")
        rate = trial.get("rate") or rt.rate
        stems = list(trial.get("recordings", []))
        plant_log = Path(rt.recordings) / f"{tid}.can.log"
        end = {
            "stopped": trial.get("stopped", ev.time),
            "ticks": ticks,
            "duration": (ticks / rate) if ticks else None,
            "stop_reason": f"stopped by {ev.source}",
            "faults": list(self._faults),
            "marks": list(self._marks),
            "controllers": sorted(set(m for m in self._modes if m)),
            "gains_end": rt.gains.current.to_dict(),
        }
        self.last, self.current = self.current, None

        def write(c: Catalog) -> None:
            for stem in stems:
                c.add_file(tid, "rrd", Path(rt.recordings) / f"{stem}.rrd")
            if plant_log.is_file():
                c.add_file(tid, "can_log", plant_log)
            rrds, _ = _finalise_files(c, tid)
            m, err = _metrics_of(c, tid, rrds)
            if err:
                end["stop_reason"] += f"; {err}"
            c.update_trial(tid, status="done", **end, **_metric_columns(m))

        self.submit(write)


def attach(runtime, *, path: str | os.PathLike | None = None, app=None) -> CatalogLink:
    """Open the catalogue at ``path`` (default ``<recordings>/catalog.sqlite``) and file the runtime's trials in it.

    A catalogue that cannot be opened is reported on stderr and in ``/api/catalog``; the console runs on.

    Args:
        runtime: the console runtime (started or not).
        path: the SQLite file.
        app: the FastAPI app whose catalogue routes should use this link (``app.state.catalog``).
    """
    import sys

    path = Path(path) if path is not None else Path(runtime.recordings) / "catalog.sqlite"
    try:
        cat, err = Catalog(path), None
    except CatalogError as exc:
        cat, err = None, str(exc)
        print(f"mipexo: {exc} -- trials are still recorded, not filed", file=sys.stderr, flush=True)
    link = CatalogLink(runtime, cat, error=err).start()
    if err:
        runtime.notify("catalog", "catalog", f"catalogue unavailable, trials are recorded but not filed: {err}")
    if app is not None:
        app.state.catalog = link
    return link

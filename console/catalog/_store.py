"""The catalogue: one SQLite file (WAL) and its repository API.

A :class:`Catalog` owns one connection, shared by the threads of the console
process under one lock (the writes are small: a row at trial start, a few at
stop).  It is never used from the engine process.  Every method returns plain
dicts (JSON columns decoded), so the API and the CLI print them as they are.

Errors: a file that is not a catalogue, a schema from a newer mipexo or a
catalogue locked by another process raise :class:`CatalogError` with the path
and what to do; bad input raises :class:`backend.params.ParameterError` naming
the field and its allowed range.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any, Iterable

from backend.params import ParameterError

from ._presets import PresetsMixin
from ._schema import FILE_KINDS, TRIAL_STATUS, migrate

__all__ = ["Catalog", "CatalogError", "SUBJECT_FIELDS", "TRIAL_SORT_KEYS", "file_digest"]

SUBJECT_FIELDS = {
    # name: (lo, hi, unit) -- [lo, hi): plausible human measures (a subnormal is no measurement); hi as the SQL CHECK
    "mass_kg": (1.0, 400.0, "kg"),
    "height_m": (0.3, 2.6, "m"),
    "thigh_m": (0.05, 1.0, "m"),
    "shank_m": (0.05, 1.0, "m"),
}
"""The body measures a subject may carry (all optional, SI units)."""

_JSON = ("controllers", "faults", "marks", "gains_start", "gains_end", "sim", "metrics", "meta", "gains")
TRIAL_SORT_KEYS = ("started", "duration", "rmse", "tau_h_rms", "tau_h_peak", "id", "controller", "status")
_TRIAL_COLS = None  # filled on first use


class CatalogError(RuntimeError):
    """The catalogue cannot be used (not a catalogue, corrupt, newer schema, locked); recording goes on without it."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"trial catalogue {self.path}: {reason}")


def file_digest(path: str | os.PathLike) -> tuple[int, str]:
    """(size in bytes, sha256 hex) of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
            n += len(block)
    return n, h.hexdigest()


def _row(cur: sqlite3.Cursor, row: tuple) -> dict:
    out = {}
    for (name, *_), v in zip(cur.description, row):
        if name in _JSON and isinstance(v, str):
            try:
                v = json.loads(v)
            except json.JSONDecodeError:
                pass
        out[name] = v
    return out


def _dump(v: Any) -> str:
    def clean(o):
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {str(k): clean(x) for k, x in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(x) for x in o]
        if hasattr(o, "item"):  # numpy scalars
            return clean(o.item())
        return o

    return json.dumps(clean(v), default=str)


class Catalog(PresetsMixin):
    """A trial catalogue file.

    Args:
        path: the SQLite file (created with its folder if missing).
        timeout: seconds to wait for a lock another process holds.

    Raises:
        CatalogError: the file is not a catalogue (corrupt), is newer than this mipexo, or stays locked.
    """

    def __init__(self, path: str | os.PathLike, *, timeout: float = 2.0) -> None:
        self.path = Path(path).absolute()
        self._lock = threading.RLock()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(str(self.path), timeout=timeout, check_same_thread=False, isolation_level=None)
        except (OSError, sqlite3.Error) as exc:
            raise CatalogError(path, f"cannot open: {exc}") from exc
        try:
            self._db.execute("PRAGMA foreign_keys = ON")
            mode = self._db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            self.journal_mode = str(mode)
            # WAL + NORMAL: no fsync per commit (a crashed console loses nothing; a power cut the last commits)
            self._db.execute("PRAGMA synchronous = NORMAL")
            check = self._db.execute("PRAGMA quick_check").fetchone()[0]
            if check != "ok":
                raise sqlite3.DatabaseError(f"integrity check failed: {check}")
            self.version_found, self.version = migrate(self._db)
        except sqlite3.OperationalError as exc:
            self._db.close()
            if "locked" in str(exc) or "busy" in str(exc):
                raise CatalogError(path, f"locked by another process ({exc}); close it or pass --catalog OTHER.sqlite") from exc
            raise CatalogError(path, f"unusable: {exc}") from exc
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise CatalogError(path, f"corrupt or not a catalogue ({exc}); move it aside (recordings are unaffected) or pass --catalog OTHER.sqlite") from exc
        except RuntimeError as exc:
            self._db.close()
            raise CatalogError(path, str(exc)) from exc

    # -- plumbing ----------------------------------------------------------------
    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> "Catalog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _q(self, sql: str, args: Iterable = ()) -> list[dict]:
        with self._lock:
            try:
                cur = self._db.execute(sql, tuple(args))
                rows = cur.fetchall()
                return [_row(cur, r) for r in rows] if cur.description else []
            except sqlite3.OperationalError as exc:
                if "locked" in str(exc) or "busy" in str(exc):
                    raise CatalogError(self.path, f"locked by another process ({exc})") from exc
                raise CatalogError(self.path, str(exc)) from exc
            except sqlite3.DatabaseError as exc:
                if isinstance(exc, sqlite3.IntegrityError):
                    raise
                raise CatalogError(self.path, f"corrupt ({exc})") from exc

    def _exec(self, sql: str, args: Iterable = ()) -> int:
        with self._lock:
            self._q(sql, args)
            return int(self._db.execute("SELECT last_insert_rowid()").fetchone()[0])

    def info(self) -> dict:
        """Path, schema version, journal mode and row counts."""
        counts = {t: self._q(f"SELECT COUNT(*) AS n FROM {t}")[0]["n"] for t in ("subjects", "sessions", "trials", "files", "presets")}
        return {"path": str(self.path), "schema_version": self.version, "journal_mode": self.journal_mode, **counts}

    # -- subjects ------------------------------------------------------------------
    def add_subject(self, code: str, *, name: str | None = None, notes: str = "", **measures: float | None) -> dict:
        """A new subject; ``measures`` are :data:`SUBJECT_FIELDS` (each optional, checked)."""
        code = (code or "").strip()
        if not code or len(code) > 64:
            raise ParameterError("Subject.code", code, "a non-empty lab code of at most 64 characters")
        vals = self._measures(measures)
        if self._q("SELECT id FROM subjects WHERE code = ?", (code,)):
            raise ParameterError("Subject.code", code, "a code no other subject has")
        sid = self._exec(
            "INSERT INTO subjects (code, name, notes, created, mass_kg, height_m, thigh_m, shank_m) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (code, name, notes or "", time.time(), *(vals.get(k) for k in SUBJECT_FIELDS)),
        )
        return self.subject(sid)

    @staticmethod
    def _measures(measures: dict) -> dict:
        out = {}
        for k, v in measures.items():
            if k not in SUBJECT_FIELDS:
                raise ParameterError(f"Subject.{k}", v, "one of " + ", ".join(SUBJECT_FIELDS))
            if v is None:
                continue
            lo, hi, unit = SUBJECT_FIELDS[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v < hi):
                raise ParameterError(f"Subject.{k}", v, f"a finite number in [{lo:g}, {hi:g}) {unit}")
            out[k] = float(v)
        return out

    def update_subject(self, ref: int | str, *, name: str | None = None, notes: str | None = None, **measures: float | None) -> dict:
        s = self.subject(ref)
        vals = self._measures(measures)
        sets = {**vals, **({"name": name} if name is not None else {}), **({"notes": notes} if notes is not None else {})}
        if sets:
            self._q(f"UPDATE subjects SET {', '.join(k + ' = ?' for k in sets)} WHERE id = ?", (*sets.values(), s["id"]))
        return self.subject(s["id"])

    def subjects(self) -> list[dict]:
        return self._q(
            "SELECT s.*, (SELECT COUNT(*) FROM trials t JOIN sessions e ON t.session_id = e.id WHERE e.subject_id = s.id) AS trials FROM subjects s ORDER BY s.code"
        )

    def subject(self, ref: int | str) -> dict:
        """By id or by code; KeyError if unknown."""
        rows = self._q("SELECT * FROM subjects WHERE id = ? OR code = ?", (ref if isinstance(ref, int) or str(ref).isdigit() else -1, str(ref)))
        if not rows:
            raise KeyError(f"no subject {ref!r}")
        return rows[0]

    # -- sessions ------------------------------------------------------------------
    def add_session(self, *, subject: int | str | None = None, operator: str = "", notes: str = "", date: str | None = None) -> dict:
        sid = self.subject(subject)["id"] if subject is not None else None
        now = time.time()
        date = date or time.strftime("%Y-%m-%d", time.localtime(now))
        try:
            time.strptime(date, "%Y-%m-%d")
        except ValueError:
            raise ParameterError("Session.date", date, "a date YYYY-MM-DD") from None
        new = self._exec("INSERT INTO sessions (subject_id, date, operator, notes, started) VALUES (?, ?, ?, ?, ?)", (sid, date, operator or "", notes or "", now))
        return self.session(new)

    def session(self, session_id: int) -> dict:
        rows = self._q("SELECT e.*, s.code AS subject FROM sessions e LEFT JOIN subjects s ON e.subject_id = s.id WHERE e.id = ?", (int(session_id),))
        if not rows:
            raise KeyError(f"no session {session_id!r}")
        return rows[0]

    def sessions(self, *, subject: int | str | None = None) -> list[dict]:
        sql = "SELECT e.*, s.code AS subject, (SELECT COUNT(*) FROM trials t WHERE t.session_id = e.id) AS trials FROM sessions e LEFT JOIN subjects s ON e.subject_id = s.id"
        if subject is None:
            return self._q(sql + " ORDER BY e.started DESC")
        return self._q(sql + " WHERE e.subject_id = ? ORDER BY e.started DESC", (self.subject(subject)["id"],))

    def update_session(self, session_id: int, *, notes: str | None = None, operator: str | None = None, closed: bool | None = None) -> dict:
        self.session(session_id)
        sets: dict[str, Any] = {}
        if notes is not None:
            sets["notes"] = notes
        if operator is not None:
            sets["operator"] = operator
        if closed is not None:
            sets["closed"] = time.time() if closed else None
        if sets:
            self._q(f"UPDATE sessions SET {', '.join(k + ' = ?' for k in sets)} WHERE id = ?", (*sets.values(), int(session_id)))
        return self.session(session_id)

    # -- trials --------------------------------------------------------------------
    def _trial_columns(self) -> set[str]:
        global _TRIAL_COLS
        if _TRIAL_COLS is None:
            _TRIAL_COLS = {r["name"] for r in self._q("PRAGMA table_info(trials)")}
        return _TRIAL_COLS

    def _fields(self, fields: dict) -> dict:
        cols = self._trial_columns()
        bad = [k for k in fields if k not in cols]
        if bad:
            raise ParameterError(f"Trial.{bad[0]}", fields[bad[0]], "a catalogue trial column: " + ", ".join(sorted(cols)))
        if "status" in fields and fields["status"] not in TRIAL_STATUS:
            raise ParameterError("Trial.status", fields["status"], "one of " + ", ".join(TRIAL_STATUS))
        return {k: (_dump(v) if k in _JSON and not isinstance(v, str) and v is not None else v) for k, v in fields.items()}

    def begin_trial(self, trial_id: str, **fields: Any) -> dict:
        """File a trial (status ``running`` unless given); ``fields`` are trial columns."""
        f = self._fields({"status": "running", "started": time.time(), **fields})
        self._q(f"INSERT INTO trials (id, {', '.join(f)}) VALUES (?{', ?' * len(f)})", (trial_id, *f.values()))
        return self.trial(trial_id)

    def update_trial(self, trial_id: str, **fields: Any) -> None:
        f = self._fields(fields)
        if f:
            self._q(f"UPDATE trials SET {', '.join(k + ' = ?' for k in f)} WHERE id = ?", (*f.values(), trial_id))

    def add_gain_changes(self, trial_id: str, changes: Iterable[dict], *, store: str = "gains") -> None:
        rows = [(trial_id, c["time"], store, c["source"], c["name"], c["old"], c["new"]) for c in changes]
        with self._lock:
            for r in rows:
                self._q("INSERT INTO gain_changes (trial_id, time, store, source, name, old, new) VALUES (?, ?, ?, ?, ?, ?, ?)", r)

    def add_event(self, trial_id: str, *, time_: float, kind: str, source: str, text: str, t: float | None = None) -> None:
        self._q("INSERT INTO trial_events (trial_id, time, kind, source, text, t) VALUES (?, ?, ?, ?, ?, ?)", (trial_id, time_, kind, source, text, t))

    def add_file(self, trial_id: str, kind: str, path: str | os.PathLike, *, digest: bool = True) -> dict:
        """Register (or refresh) a file of a trial with its size and sha256 (``digest=False``: later)."""
        if kind not in FILE_KINDS:
            raise ParameterError("File.kind", kind, "one of " + ", ".join(FILE_KINDS))
        p = Path(path).resolve()
        size, sha = file_digest(p) if digest and p.is_file() else (p.stat().st_size if p.is_file() else None, None)
        self._q(
            "INSERT INTO files (trial_id, kind, path, bytes, sha256, created) VALUES (?, ?, ?, ?, ?, ?) "
            "ON CONFLICT (trial_id, path) DO UPDATE SET kind = excluded.kind, bytes = excluded.bytes, sha256 = excluded.sha256",
            (trial_id, kind, str(p), size, sha, time.time()),
        )
        return self._q("SELECT * FROM files WHERE trial_id = ? AND path = ?", (trial_id, str(p)))[0]

    def files(self, trial_id: str) -> list[dict]:
        return self._q("SELECT * FROM files WHERE trial_id = ? ORDER BY id", (trial_id,))

    def file(self, file_id: int) -> dict:
        rows = self._q("SELECT * FROM files WHERE id = ?", (int(file_id),))
        if not rows:
            raise KeyError(f"no file {file_id!r}")
        return rows[0]

    _LIST = (
        "SELECT t.*, e.subject_id AS subject_id, s.code AS subject, e.date AS session_date FROM trials t "
        "LEFT JOIN sessions e ON t.session_id = e.id LEFT JOIN subjects s ON e.subject_id = s.id"
    )

    def trial(self, trial_id: str, *, details: bool = True) -> dict:
        """One trial with (``details``) its files, gain changes and events; KeyError if unknown."""
        rows = self._q(self._LIST + " WHERE t.id = ?", (trial_id,))
        if not rows:
            raise KeyError(f"no trial {trial_id!r}")
        t = rows[0]
        if details:
            t["files"] = self.files(trial_id)
            t["gain_changes"] = self._q("SELECT time, store, source, name, old, new FROM gain_changes WHERE trial_id = ? ORDER BY time, id", (trial_id,))
            t["events"] = self._q("SELECT time, kind, source, text, t FROM trial_events WHERE trial_id = ? ORDER BY time, id", (trial_id,))
        return t

    def trials(
        self,
        *,
        subject: int | str | None = None,
        session: int | None = None,
        date: str | None = None,
        controller: str | None = None,
        status: str | None = None,
        sort: str = "started",
        descending: bool = True,
        limit: int | None = None,
    ) -> list[dict]:
        """Trials, filtered (``controller`` matches any mode that ran) and sorted by a column of :data:`TRIAL_SORT_KEYS`."""
        if sort not in TRIAL_SORT_KEYS:
            raise ParameterError("sort", sort, "one of " + ", ".join(TRIAL_SORT_KEYS))
        where, args = [], []
        if subject is not None:
            where.append("e.subject_id = ?")
            args.append(self.subject(subject)["id"])
        if session is not None:
            where.append("t.session_id = ?")
            args.append(int(session))
        if date is not None:
            where.append("strftime('%Y-%m-%d', t.started, 'unixepoch', 'localtime') = ?")
            args.append(date)
        if controller is not None:
            where.append("(t.controller = ? OR t.controllers LIKE ?)")
            args += [controller, f'%"{controller}"%']
        if status is not None:
            if status not in TRIAL_STATUS:
                raise ParameterError("status", status, "one of " + ", ".join(TRIAL_STATUS))
            where.append("t.status = ?")
            args.append(status)
        sql = self._LIST + (" WHERE " + " AND ".join(where) if where else "")
        sql += f" ORDER BY t.{sort} IS NULL, t.{sort} {'DESC' if descending else 'ASC'}, t.id"
        if limit is not None:
            sql += f" LIMIT {int(limit)}"
        return self._q(sql, args)

    def running_trials(self) -> list[dict]:
        return self._q(self._LIST + " WHERE t.status = 'running' ORDER BY t.started")

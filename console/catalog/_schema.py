"""The catalogue's SQLite schema, its version and the migrations between versions.

``PRAGMA user_version`` holds the schema version.  :data:`MIGRATIONS` maps a
version ``v`` to the SQL that takes a catalogue from ``v - 1`` to ``v``; opening
an older catalogue applies the missing steps in one transaction each, and a
catalogue written by a newer mipexo is refused (never half-understood).

Personal data: a subject is a lab code (``code``, required) and optionally a
name, body mass and segment lengths -- what the controller's model and a lab's
bookkeeping need (docs/CATALOG.md).  No birth date, address or health record.
"""

from __future__ import annotations

import sqlite3

__all__ = ["SCHEMA_VERSION", "MIGRATIONS", "migrate", "TRIAL_STATUS", "FILE_KINDS"]

TRIAL_STATUS = ("running", "done", "interrupted")
FILE_KINDS = ("rrd", "rrd_salvaged", "can_log", "warm_start", "report", "other")

_V1 = """
CREATE TABLE subjects (
    id        INTEGER PRIMARY KEY,
    code      TEXT NOT NULL UNIQUE,          -- a lab code, e.g. "S07"
    name      TEXT,                          -- optional; leave empty for pseudonymous studies
    mass_kg   REAL CHECK (mass_kg IS NULL OR (mass_kg > 0 AND mass_kg < 400)),
    height_m  REAL CHECK (height_m IS NULL OR (height_m > 0 AND height_m < 2.6)),
    thigh_m   REAL CHECK (thigh_m IS NULL OR (thigh_m > 0 AND thigh_m < 1.0)),
    shank_m   REAL CHECK (shank_m IS NULL OR (shank_m > 0 AND shank_m < 1.0)),
    notes     TEXT NOT NULL DEFAULT '',
    created   REAL NOT NULL
);
CREATE TABLE sessions (
    id         INTEGER PRIMARY KEY,
    subject_id INTEGER REFERENCES subjects(id),
    date       TEXT NOT NULL,                -- YYYY-MM-DD (local)
    operator   TEXT NOT NULL DEFAULT '',
    notes      TEXT NOT NULL DEFAULT '',
    started    REAL NOT NULL,
    closed     REAL
);
CREATE TABLE trials (
    id            TEXT PRIMARY KEY,          -- the console's trial id (also the .rrd stem)
    session_id    INTEGER REFERENCES sessions(id),
    number        INTEGER,
    status        TEXT NOT NULL CHECK (status IN ('running', 'done', 'interrupted')),
    origin        TEXT NOT NULL DEFAULT 'live',   -- live | simulate | reproduce | ...
    leg           TEXT,
    preset        TEXT,                      -- simulated leg preset (rig_like, paper)
    gain_preset   TEXT,                      -- named gain preset the trial started with
    plant         TEXT,
    controller    TEXT,                      -- at start
    controllers   TEXT NOT NULL DEFAULT '[]',-- JSON list of the modes that ran
    predictor     TEXT,
    pilot         TEXT,
    rate          REAL,
    started       REAL NOT NULL,
    stopped       REAL,
    duration      REAL,
    ticks         INTEGER,
    stop_reason   TEXT,
    faults        TEXT NOT NULL DEFAULT '[]',
    marks         TEXT NOT NULL DEFAULT '[]',
    notes         TEXT NOT NULL DEFAULT '',
    gains_start   TEXT NOT NULL DEFAULT '{}',
    gains_end     TEXT,
    sim           TEXT NOT NULL DEFAULT '{}',
    predictor_start TEXT NOT NULL DEFAULT 'cold' CHECK (predictor_start IN ('cold', 'warm')),
    warm_start_from TEXT,                    -- trial whose predictor state this one started from
    metrics       TEXT,                      -- JSON: rmse, mae, mse, nmse, tau_h_rms, tau_h_peak, *_steady, cycles, per mode
    rmse          REAL,
    tau_h_rms     REAL,
    tau_h_peak    REAL,
    console_pid   INTEGER,
    console_start INTEGER,                   -- the console process's start time (/proc, clock ticks)
    recording     TEXT,                      -- .rrd stem
    meta          TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX trials_status ON trials(status);
CREATE INDEX trials_session ON trials(session_id);
CREATE TABLE gain_changes (
    id       INTEGER PRIMARY KEY,
    trial_id TEXT NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    time     REAL NOT NULL,
    store    TEXT NOT NULL,                  -- gains | sim
    source   TEXT NOT NULL,                  -- api | slider | preset:NAME | ...
    name     TEXT NOT NULL,
    old      REAL,
    new      REAL
);
CREATE INDEX gain_changes_trial ON gain_changes(trial_id);
CREATE TABLE trial_events (
    id       INTEGER PRIMARY KEY,
    trial_id TEXT NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    time     REAL NOT NULL,
    kind     TEXT NOT NULL,                  -- mark | fault | controller | record | trial
    source   TEXT NOT NULL,
    text     TEXT NOT NULL,
    t        REAL                            -- engine time (s) where known
);
CREATE INDEX trial_events_trial ON trial_events(trial_id);
CREATE TABLE files (
    id       INTEGER PRIMARY KEY,
    trial_id TEXT NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    kind     TEXT NOT NULL,
    path     TEXT NOT NULL,
    bytes    INTEGER,
    sha256   TEXT,
    created  REAL NOT NULL,
    UNIQUE (trial_id, path)
);
CREATE TABLE presets (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL,
    subject_key INTEGER NOT NULL DEFAULT 0,  -- subjects.id, or 0 for a lab-wide preset
    gains       TEXT NOT NULL,               -- JSON of backend.gains.Gains
    source      TEXT NOT NULL DEFAULT '',
    created     REAL NOT NULL,
    UNIQUE (name, subject_key)
);
"""

MIGRATIONS: dict[int, str] = {1: _V1}
"""version -> SQL from version - 1 (one transaction each)."""

SCHEMA_VERSION = max(MIGRATIONS)


def migrate(conn: sqlite3.Connection) -> tuple[int, int]:
    """Bring ``conn``'s schema to :data:`SCHEMA_VERSION`.

    Returns:
        (version found, version now).

    Raises:
        RuntimeError: the catalogue was written by a newer mipexo.
    """
    found = int(conn.execute("PRAGMA user_version").fetchone()[0])
    if found > SCHEMA_VERSION:
        raise RuntimeError(f"catalogue schema version {found} is newer than this mipexo's ({SCHEMA_VERSION}): upgrade mipexo")
    for v in range(found + 1, SCHEMA_VERSION + 1):
        conn.executescript("BEGIN;\n" + MIGRATIONS[v] + f"\nPRAGMA user_version = {v};\nCOMMIT;")
    return found, SCHEMA_VERSION

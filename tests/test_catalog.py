"""Catalogue unit tests (no engine): schema and migrations, the repository API, presets checked with
the gains' ranges, metrics read back from an .rrd of known signals, interrupted trials recovered
from a truncated recording, corrupt / locked / newer catalogue files, the CLI."""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from backend.params import ParameterError
from backend.telemetry import SAMPLE_DTYPE
from console.catalog import SCHEMA_VERSION, Catalog, CatalogError, read_trial, recover_interrupted, trial_metrics
from console.recording.recorder import TrialRecorder

RATE = 1000.0
ERR = 0.01  # theta_h - theta (rad)
TAU = 2.0  # amplitude of tau_h (N·m)


def synthetic_rrd(path, *, seconds: float = 4.0, close: bool = True, mode=None) -> TrialRecorder:
    """A 1-DOF recording of known signals: theta_h = 0.5 sin(2 pi t), theta = theta_h - ERR, tau_h = TAU sin(2 pi t),
    a gait event at every whole second (1 Hz cycles)."""
    n = int(seconds * RATE)
    r = np.zeros(n, dtype=SAMPLE_DTYPE)
    t = np.arange(n) / RATE
    r["tick"] = np.arange(n)
    r["t"] = t
    r["theta_h"] = 0.5 * np.sin(2 * np.pi * t)
    r["theta"] = r["theta_h"] - ERR
    r["theta_hat"] = r["theta_h"]
    r["tau_h"] = TAU * np.sin(2 * np.pi * t)
    r["gait_event"] = (np.arange(n) % 1000 == 0).astype(float)
    r["mode"] = 1 if mode is None else mode
    r["trial"] = 1
    r["n_joints"] = 1
    rec = TrialRecorder(path, trial_id=path.stem, meta={"test": True}, dt=1.0 / RATE)
    for k in range(0, n, 100):
        rec.add(r[k : k + 100])
        rec.flush()
    if close:
        rec.close("test")
    else:
        rec.rec.flush(timeout_sec=5.0)
    return rec


@pytest.fixture
def cat(tmp_path):
    c = Catalog(tmp_path / "catalog.sqlite")
    yield c
    c.close()


def test_schema_version_wal_and_newer_schema_refused(tmp_path):
    p = tmp_path / "c.sqlite"
    with Catalog(p) as c:
        assert c.version == SCHEMA_VERSION and c.version_found == 0 and c.journal_mode == "wal"
    with Catalog(p) as c:  # reopening migrates nothing
        assert c.version_found == SCHEMA_VERSION
    con = sqlite3.connect(p)
    con.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    con.close()
    with pytest.raises(CatalogError, match="newer than this mipexo"):
        Catalog(p)


def test_corrupt_file_is_a_clear_error(tmp_path):
    p = tmp_path / "catalog.sqlite"
    p.write_bytes(b"this is not SQLite " * 400)
    with pytest.raises(CatalogError) as exc:
        Catalog(p)
    assert "corrupt or not a catalogue" in str(exc.value) and str(p) in str(exc.value)


def test_locked_catalogue_is_a_clear_error(tmp_path):
    p = tmp_path / "catalog.sqlite"
    Catalog(p).close()
    c = Catalog(p, timeout=0.2)
    other = sqlite3.connect(p, isolation_level=None)
    other.execute("BEGIN EXCLUSIVE")
    try:
        with pytest.raises(CatalogError, match="locked"):
            c.begin_trial("t1")
    finally:
        other.execute("ROLLBACK")
        other.close()
    c.begin_trial("t1")  # free again
    assert c.trial("t1")["status"] == "running"
    c.close()


def test_subjects_sessions_and_their_checks(cat):
    s = cat.add_subject("S01", name="", mass_kg=72.5, thigh_m=0.45)
    assert s["code"] == "S01" and s["mass_kg"] == 72.5 and s["height_m"] is None
    with pytest.raises(ParameterError, match=r"Subject.mass_kg = 0 is not allowed: must be a finite number in \[1, 400\) kg"):
        cat.add_subject("S02", mass_kg=0)
    with pytest.raises(ParameterError, match="Subject.code"):
        cat.add_subject("S01")
    with pytest.raises(ParameterError, match="Subject.age"):
        cat.add_subject("S03", age=30)
    assert cat.update_subject("S01", height_m=1.8)["height_m"] == 1.8
    e = cat.add_session(subject="S01", operator="op", date="2026-12-01")
    assert e["subject"] == "S01" and e["date"] == "2026-12-01"
    with pytest.raises(ParameterError, match="Session.date"):
        cat.add_session(subject="S01", date="01/12/2026")
    with pytest.raises(KeyError):
        cat.add_session(subject="nobody")


def test_trials_filter_sort_and_files(cat, tmp_path):
    cat.add_subject("S01")
    cat.add_subject("S02")
    e1 = cat.add_session(subject="S01")["id"]
    e2 = cat.add_session(subject="S02")["id"]
    cat.begin_trial("a", session_id=e1, controller="mip", controllers=["mip"], started=1000.0, leg="1dof", pilot="sine")
    cat.begin_trial("b", session_id=e1, controller="mip", controllers=["mip", "sac"], started=2000.0)
    cat.begin_trial("c", session_id=e2, controller="sac", controllers=["sac"], started=3000.0)
    cat.update_trial("a", status="done", rmse=3e-3)
    cat.update_trial("b", status="done", rmse=1e-3)
    assert [t["id"] for t in cat.trials()] == ["c", "b", "a"]
    assert [t["id"] for t in cat.trials(sort="rmse", descending=False)] == ["b", "a", "c"]  # no figure: last
    assert [t["id"] for t in cat.trials(subject="S01")] == ["b", "a"]
    assert [t["id"] for t in cat.trials(controller="sac")] == ["c", "b"]  # b ran SAC too
    assert [t["id"] for t in cat.trials(status="running")] == ["c"]
    with pytest.raises(ParameterError, match="status"):
        cat.update_trial("a", status="finished")
    f = tmp_path / "x.bin"
    f.write_bytes(b"mipexo" * 1000)
    row = cat.add_file("a", "rrd", f)
    assert row["bytes"] == 6000 and row["sha256"] == hashlib.sha256(f.read_bytes()).hexdigest()


def test_presets_are_checked_with_the_gain_ranges(cat):
    cat.add_subject("S01")
    p = cat.save_preset("soft", {"k_s": 50.0})
    assert p["gains"]["k_s"] == 50.0 and p["gains"]["alpha"] == 100.0 and p["subject"] is None
    with pytest.raises(ParameterError, match=r"Gains.alpha = 0.5 is not allowed: must be a finite number in \(1, 1000\]"):
        cat.save_preset("bad", {"alpha": 0.5})
    with pytest.raises(ParameterError, match="Gains.k_x"):
        cat.save_preset("bad", {"k_x": 1.0})
    cat.save_preset("soft", {"k_s": 80.0}, subject="S01")  # the subject's own overrides the lab-wide one
    assert cat.preset("soft", subject="S01")["gains"]["k_s"] == 80.0
    assert cat.preset("soft")["gains"]["k_s"] == 50.0
    assert [p["subject"] for p in cat.presets(subject="S01")] == ["S01", None]
    cat.delete_preset("soft", subject="S01")
    assert cat.preset("soft", subject="S01")["gains"]["k_s"] == 50.0


def test_warm_start_offered_for_same_subject_leg_and_pilot(cat, tmp_path):
    cat.add_subject("S01")
    e = cat.add_session(subject="S01")["id"]
    state = tmp_path / "a.warm.json"
    state.write_text("{}")
    cat.begin_trial("a", session_id=e, leg="1dof", pilot="sine", started=1.0)
    cat.add_file("a", "warm_start", state)
    assert cat.warm_start_for(subject="S01", leg="1dof", pilot="sine") is None  # still running
    cat.update_trial("a", status="done")
    offer = cat.warm_start_for(subject="S01", leg="1dof", pilot="sine")
    assert offer["trial_id"] == "a" and offer["path"] == str(state.resolve())
    assert cat.warm_start_for(subject="S01", leg="1dof", pilot="multi") is None
    assert cat.warm_start_for(subject="S01", leg="two-link", pilot="sine") is None


def test_metrics_from_a_recording_of_known_signals(tmp_path):
    p = tmp_path / "known.rrd"
    synthetic_rrd(p, seconds=4.0)
    data = read_trial(p)
    assert data.n == 4000 and data.leg == "1dof"
    m = trial_metrics(data)
    assert m["rmse"] == pytest.approx(ERR, rel=1e-12)
    assert m["mae"] == pytest.approx(ERR, rel=1e-12)
    assert m["tau_h_rms"] == pytest.approx(TAU / math.sqrt(2), rel=1e-9)
    assert m["tau_h_peak"] == pytest.approx(TAU, rel=1e-5)
    assert len(m["cycles"]) == 4 and all(c["rmse"] == pytest.approx(ERR) for c in m["cycles"])
    assert m["by_mode"]["mip"]["ticks"] == 4000


def test_mip_and_sac_in_one_trial_give_per_mode_figures(tmp_path):
    p = tmp_path / "both.rrd"
    mode = np.where(np.arange(4000) < 2000, 1, 2)
    synthetic_rrd(p, mode=mode)
    by = trial_metrics(read_trial(p))["by_mode"]
    assert by["mip"]["ticks"] == 2000 and by["sac"]["ticks"] == 2000


def test_interrupted_trial_recovered_from_a_truncated_recording(cat, tmp_path):
    p = tmp_path / "cut.rrd"
    synthetic_rrd(p, seconds=3.0)
    raw = p.read_bytes()
    p.write_bytes(raw[: int(len(raw) * 0.7)])  # the console died mid-write
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    cat.begin_trial("cut", console_pid=dead.pid, console_start=None)
    cat.add_file("cut", "rrd", p, digest=False)
    cat.begin_trial("alive", console_pid=1)  # pid 1 lives: another console's trial is left alone
    assert recover_interrupted(cat, me=-1) == ["cut"]
    t = cat.trial("cut")
    assert t["status"] == "interrupted" and t["stop_reason"].startswith("console died")
    assert 500 < t["ticks"] < 3000 and t["rmse"] == pytest.approx(ERR, rel=1e-9)
    kinds = {f["kind"]: f for f in t["files"]}
    assert kinds["rrd"]["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()
    assert kinds["rrd_salvaged"]["bytes"] < len(raw)
    assert cat.trial("alive")["status"] == "running"


def test_cli_list_json_export_and_report(tmp_path):
    db = tmp_path / "catalog.sqlite"
    rrd = tmp_path / "t1.rrd"
    synthetic_rrd(rrd)
    with Catalog(db) as c:
        c.add_subject("S01")
        e = c.add_session(subject="S01")["id"]
        c.begin_trial("t1", session_id=e, controller="mip", leg="1dof", pilot="sine")
        c.add_file("t1", "rrd", rrd)
        m = trial_metrics(read_trial(rrd))
        c.update_trial("t1", status="done", duration=4.0, metrics=m, rmse=m["rmse"], tau_h_rms=m["tau_h_rms"])
    run = lambda *a: subprocess.run([sys.executable, "-m", "console", *a, "--catalog", str(db)], capture_output=True, text=True, cwd=tmp_path)  # noqa: E731
    out = run("trials", "list", "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert {"id", "subject", "session", "controller", "leg", "status", "duration", "rmse", "tau_h_rms", "rrd"} <= set(rows[0])
    assert rows[0]["id"] == "t1" and rows[0]["subject"] == "S01" and rows[0]["status"] == "done"
    assert rows[0]["rmse"] == pytest.approx(ERR) and rows[0]["rrd"] == str(rrd.resolve())
    csv_out = run("trials", "export", "--format", "csv")
    assert csv_out.stdout.splitlines()[0].startswith("id,subject,session,controller,leg,status,duration,rmse,tau_h_rms,rrd")
    pq = tmp_path / "t.parquet"
    assert run("trials", "export", "--format", "parquet", "--out", str(pq)).returncode == 0
    import pyarrow.parquet as pqm

    assert pqm.read_table(pq).to_pylist()[0]["rmse"] == pytest.approx(ERR)
    rep = run("trials", "report", "t1", "--out", str(tmp_path / "rep"))
    assert rep.returncode == 0, rep.stderr
    html = (tmp_path / "rep.html").read_text()
    assert "<svg" in html and "Per gait cycle" in html and f"{ERR:.4g}" in html
    assert (tmp_path / "rep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    missing = subprocess.run([sys.executable, "-m", "console", "trials", "list", "--catalog", str(tmp_path / "none.sqlite")], capture_output=True, text=True)
    assert missing.returncode != 0 and "no trial catalogue" in missing.stderr


def test_simulate_files_its_run_in_a_catalogue(tmp_path):
    db = tmp_path / "lab.sqlite"
    out = subprocess.run(
        [sys.executable, "-m", "console", "simulate", "--controller", "sac", "--duration", "3", "--csv", str(tmp_path / "r.csv"), "--rrd", str(tmp_path / "r.rrd"), "--catalog", str(db)],
        capture_output=True, text=True, cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    sidecar = json.loads((tmp_path / "r.csv.json").read_text())
    with Catalog(db) as c:
        (t,) = c.trials()
        assert t["origin"] == "simulate" and t["status"] == "done" and t["controller"] == "sac" and t["ticks"] == sidecar["ticks"]
        assert t["rmse"] == sidecar["metrics"]["rmse"] and t["tau_h_rms"] == sidecar["metrics"]["tau_h_rms"]
        kinds = sorted(f["kind"] for f in c.files(t["id"]))
        assert kinds == ["other", "other", "rrd"]
        # the run's own figures agree with the figures of its recording
        assert trial_metrics(read_trial(tmp_path / "r.rrd"))["rmse"] == pytest.approx(t["rmse"], rel=1e-6)


@pytest.mark.slow
def test_reproduce_files_every_run(tmp_path):
    db, js = tmp_path / "lab.sqlite", tmp_path / "t1.json"
    out = subprocess.run([sys.executable, "-m", "console", "reproduce", "--json", str(js), "--catalog", str(db)], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    doc = json.loads(js.read_text())
    with Catalog(db) as c:
        rows = c.trials(sort="id")
        assert len(rows) == 3 * len(doc["conditions"]) and {r["origin"] for r in rows} == {"reproduce"}
        for cond in doc["conditions"]:
            mine = {r["meta"]["run"]: r for r in rows if r["meta"]["condition"] == cond["name"]}
            assert mine["sac"]["controller"] == "sac" and mine["mip_paper"]["predictor"] == "paper"
            assert mine["sac"]["rmse"] / mine["mip"]["rmse"] == pytest.approx(cond["results"]["sac"]["rmse"] / cond["results"]["mip"]["rmse"], rel=1e-12)


def test_live_link_waits_out_a_lock_and_reports_it(tmp_path):
    """A catalogue locked by another process: the link's writes wait in its queue, the operator is told, nothing is lost."""
    import threading
    import time

    from console.catalog import attach
    from console.live.runtime import Runtime

    rt = Runtime(recordings=tmp_path)  # not started: the link needs only its events
    link = attach(rt)
    link.catalog._db.execute("PRAGMA busy_timeout = 100")
    other = sqlite3.connect(link.catalog.path, isolation_level=None, check_same_thread=False)
    other.execute("BEGIN EXCLUSIVE")
    release = threading.Timer(1.5, lambda: other.execute("ROLLBACK"))
    release.start()
    link.submit(lambda c: c.begin_trial("t-locked", controller="mip"))
    assert link.sync(20.0)
    release.join()
    other.close()
    texts = [e.text for e in rt.events if e.kind == "catalog"]
    assert any("locked" in t for t in texts) and texts[-1] == "catalogue writable again"
    assert link.catalog.trial("t-locked")["status"] == "running" and link.dropped == 0 and link.error is None
    link.close()

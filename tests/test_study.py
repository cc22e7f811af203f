"""Studies: sweeps on a loopback Dask LocalCluster, Parquet rows, resume, failures, determinism, tuning, report."""

from __future__ import annotations

import math
import re

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from backend.params import ParameterError
from console.study import COMPARED_EXCLUDED, evaluate, local_client, parse_spec, run_study

DURATION = 1.5  # s: one full and one partial cycle of the 1 Hz sine; enough for every figure


def _spec(grid=None, n_alpha=1, seeds=(0, 1)):
    return parse_spec(
        {
            "study": {"name": "t", "duration": DURATION, "seeds": list(seeds), "preset": "rig_like"},
            "grid": grid or {"controller": ["sac", "mip"], "gains.k_s": [50.0, 5000.0]},
            "random": {"gains.alpha": {"low": 20.0, "high": 200.0, "n": n_alpha, "log": True}},
        }
    )


@pytest.fixture(scope="module")
def client2():
    with local_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def swept(client2, tmp_path_factory):
    """One 2-worker study of 8 points (4 of them out of range on purpose)."""
    out = tmp_path_factory.mktemp("sweep")
    res = run_study(_spec(), out, client=client2)
    return out, res


def test_local_cluster_is_loopback_with_one_thread_per_worker(client2):
    info = client2.scheduler_info()
    assert info["address"].startswith("tcp://127.0.0.1:")
    assert len(info["workers"]) == 2
    for addr, w in info["workers"].items():
        assert addr.startswith("tcp://127.0.0.1:")
        assert w["nthreads"] == 1
    import os

    import psutil

    pids = {os.getpid(), *client2.run(os.getpid).values()}
    listening = [c.laddr for p in pids for c in psutil.Process(p).net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
    assert len(listening) >= 3 and {a.ip for a in listening} == {"127.0.0.1"}


def test_two_worker_study_writes_the_documented_schema(swept):
    out, res = swept
    table = pq.read_table(out / "results.parquet")
    s = table.schema
    want = {
        "controller": pa.string(), "gains.k_s": pa.float64(), "gains.alpha": pa.float64(), "seed": pa.int64(), "point_id": pa.string(),
        "rmse": pa.float64(), "rmse_steady": pa.float64(), "tau_h_rms": pa.float64(), "tau_h_peak": pa.float64(),
        "error": pa.string(), "wall_s": pa.float64(), "fault": pa.string(), "cycle_tau_h_peak": pa.list_(pa.float64()),
        "mipexo_version": pa.string(), "git_rev": pa.string(),
        "leg": pa.string(), "duration": pa.float64(), "model_error": pa.float64(), "preset": pa.string(), "overrides": pa.string(),
    }
    for name, typ in want.items():
        assert s.field(name).type == typ, name
    assert table.num_rows == res.total == 8 and res.ran == 8
    rows = table.to_pylist()
    assert len({r["point_id"] for r in rows}) == 8
    assert all(re.fullmatch(r"[0-9a-f]{16}", r["point_id"]) for r in rows)
    good = [r for r in rows if r["gains.k_s"] == 50.0]
    assert len(good) == 4
    for r in good:
        assert r["error"] is None and r["fault"] is None
        assert 1e-5 < r["rmse"] < 0.1 and 0.01 < r["tau_h_rms"] < 10.0 and r["tau_h_peak"] >= r["tau_h_rms"]
        assert r["n_cycles"] >= 1 and len(r["cycle_tau_h_peak"]) == r["n_cycles"]
        assert max(r["cycle_tau_h_peak"]) <= r["tau_h_peak"] + 1e-12
        assert r["wall_s"] > 0 and r["git_rev"] != ""
        assert (r["leg"], r["duration"], r["model_error"], r["preset"]) == ("1dof", DURATION, 0.0, "rig_like")
        assert r["overrides"] == f"gains.k_s=50.0 gains.alpha={r['gains.alpha']!r}"
    assert s.get_field_index("controller") == 0 and s.names.count("controller") == 1  # a varied key is not repeated


def test_a_failing_point_is_recorded_and_the_rest_complete(swept):
    out, res = swept
    rows = pq.read_table(out / "results.parquet").to_pylist()
    bad = [r for r in rows if r["gains.k_s"] == 5000.0]
    assert res.failed == len(bad) == 4
    for r in bad:
        assert "Gains.k_s = 5000.0" in r["error"] and "[0, 2000]" in r["error"]
        assert r["rmse"] is None and r["tau_h_rms"] is None
    assert all(r["error"] is None for r in rows if r["gains.k_s"] == 50.0)


def test_resume_runs_only_the_missing_points(swept, client2, tmp_path):
    out, _ = swept
    full = pq.read_table(out / "results.parquet").to_pylist()
    kept = [r for r in full if r["gains.k_s"] == 50.0][:3]
    pq.write_table(pa.Table.from_pylist(kept, schema=pq.read_schema(out / "results.parquet")), tmp_path / "results.parquet")
    res = run_study(_spec(), tmp_path, client=client2, resume=True)
    # the one dropped good point and the 4 failed ones (an error row is never "done") run again
    assert (res.skipped, res.ran, res.failed) == (3, 5, 4)
    after = {r["point_id"]: r for r in pq.read_table(tmp_path / "results.parquet").to_pylist()}
    assert len(after) == 8
    for r in kept:  # untouched: the same wall time proves they did not run again
        assert after[r["point_id"]]["wall_s"] == r["wall_s"]


def test_same_seeds_give_identical_rows_on_one_and_two_workers(swept, tmp_path):
    out, _ = swept
    with local_client(workers=1) as c1:
        run_study(_spec(), tmp_path, client=c1, batch=3)  # and points shared out 3 to a task
    a = pq.read_table(out / "results.parquet").to_pylist()
    b = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert [r["point_id"] for r in a] == [r["point_id"] for r in b]
    for ra, rb in zip(a, b):
        for k in ra:
            if k not in COMPARED_EXCLUDED:
                assert ra[k] == rb[k], k  # bit-identical floats, lists and errors
    assert any(ra["rmse"] is not None and ra["rmse"] != rc["rmse"] for ra, rc in zip(a[::2], a[1::2]))  # the seeds matter


@pytest.mark.parametrize(
    ("doc", "field", "allowed"),
    [
        ({"study": {"duration": 0.0}}, "[study].duration", "(0, 3600]"),
        ({"study": {"seeds": [1, 1]}}, "[study].seeds", "distinct"),
        ({"study": {"leg": "3dof"}}, "[study].leg", "'1dof', 'two-link'"),
        ({"study": {}, "grid": {"gains.k_z": [1.0]}}, "[grid].'gains.k_z'", "a field of gains: k_s"),
        ({"study": {}, "grid": {"model_error": [1.0]}}, "[grid].'model_error'", "[0, 1)"),
        ({"study": {}, "random": {"gains.alpha": {"low": 5.0, "high": 1.0, "n": 2}}}, "[random].'gains.alpha'.low/high", "low < high"),
        ({"study": {}, "random": {"gains.alpha": {"low": 0.0, "high": 1.0, "n": 2, "log": True}}}, "[random].'gains.alpha'.low", "> 0"),
        ({"study": {"colour": 1}}, "[study].colour", "one of name, leg"),
    ],
)
def test_spec_errors_name_the_key_and_the_allowed_range(doc, field, allowed):
    with pytest.raises(ParameterError) as e:
        parse_spec(doc)
    assert e.value.field == field and allowed in e.value.allowed


def test_random_draws_are_in_range_and_reproducible():
    doc = {"study": {"sample_seed": 3}, "random": {"gains.alpha": {"low": 10.0, "high": 1000.0, "n": 50, "log": True}}}
    a, b = parse_spec(doc).axes["gains.alpha"], parse_spec(doc).axes["gains.alpha"]
    assert a == b and len(a) == 50 and all(10.0 <= v <= 1000.0 for v in a)
    logs = [math.log10(v) for v in a]
    assert sum(v < 2.0 for v in logs) > 10 and sum(v > 2.0 for v in logs) > 10  # log-uniform: both decades drawn
    doc["study"]["sample_seed"] = 4
    assert parse_spec(doc).axes["gains.alpha"] != a


def test_report_draws_pngs_and_one_self_contained_page(client2, tmp_path):
    from console.study._report import report

    spec = _spec({"controller": ["sac", "mip"], "model_error": [0.0, 0.2], "gains.k_s": [50.0, 200.0]}, n_alpha=2, seeds=(0,))
    run_study(spec, tmp_path / "s", client=client2)
    rep = report(tmp_path / "s")
    names = {p.name for p in rep.figures}
    assert {"heatmap_ratio.png", "heatmap_tau_h.png", "model_error_k_s.png", "model_error_alpha.png", "learning.png"} <= names
    for p in rep.figures:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = rep.html.read_text()
    assert page.count("data:image/png;base64,") == len(rep.figures)
    assert not re.search(r"(src|href)=['\"]?(https?:)?//", page)  # nothing fetched from anywhere


def test_ctrl_c_keeps_the_finished_rows_and_resume_completes_them(client2, tmp_path):
    spec = _spec({"controller": ["mip"], "gains.k_s": [40.0, 60.0, 80.0, 120.0]}, seeds=(0,))

    def interrupt(done: int, failed: bool) -> None:
        if done == 2:
            raise KeyboardInterrupt  # what Ctrl-C raises in the driver

    res = run_study(spec, tmp_path, client=client2, progress=interrupt)
    assert res.interrupted and res.ran == 2
    rows = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert len(rows) == 2 and all(r["error"] is None for r in rows)
    res = run_study(spec, tmp_path, client=client2, resume=True)
    assert (res.skipped, res.ran, res.interrupted) == (2, 2, False)
    assert pq.read_table(tmp_path / "results.parquet").num_rows == 4


def test_cli_refuses_to_overwrite_and_names_bad_keys(swept, tmp_path, capsys):
    from console.cli import main

    out, _ = swept
    good = tmp_path / "s.toml"
    good.write_text('[study]\nduration = 1.0\n[grid]\n"gains.k_s" = [50.0]\n')
    assert main(["sweep", str(good), "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    bad = tmp_path / "b.toml"
    bad.write_text('[study]\nduration = 1.0\n[grid]\n"gains.alpha" = [0.5]\n"sensors.colour" = [1]\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "[grid].'sensors.colour'" in err and "a field of sensors" in err


def test_a_two_link_point_runs_through_the_same_adapter():
    spec = parse_spec({"study": {"leg": "two-link", "duration": 1.5, "model_error": 0.2, "pilot": "gait", "speed": 0.8}, "grid": {"gains.k_s": [100.0, -1.0]}})
    ok, bad = (evaluate(p) for p in spec.points())
    assert ok["error"] is None and ok["fault"] is None and ok["n_cycles"] >= 1
    assert 1e-4 < ok["rmse"] < 0.1 and 0.01 < ok["tau_h_rms"] <= ok["tau_h_peak"]
    assert "Gains.k_s = -1.0" in bad["error"]

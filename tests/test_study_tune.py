"""``tune``: Optuna ask/tell on Dask finds the optimum we can compute, honours the constraints, resumes.

The known answer: the anticipating predictor learns θ_target,n+1 = θ̂_n + L ê_n, so the
repeating error shrinks as e_n+1 = (1 - L K / (Z + 2K)) e_n (NOTES.md). On the paper's
light bar Z << K, so the dead-beat gain is L = 2 and the RMSE over a run is smallest there:
an interior optimum of ``gains.learn_gain``, which we also find by brute force below.
"""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest

from backend.params import ParameterError
from console.study import evaluate, local_client, parse_spec
from console.study._tune import _conditions, _judge, load_gains_file, parse_tune, tune

CHOICES = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]


def _doc(params, **tune_opts):
    return {
        "study": {"name": "L", "duration": 1.5, "seeds": [0], "preset": "paper"},
        "grid": {"model_error": [0.0, 0.2]},
        "tune": {"objective": "rmse", "params": params, **tune_opts},
    }


@pytest.fixture(scope="module")
def client2():
    with local_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def brute():
    """(objective, constraints) of every grid candidate, run directly (no Dask, no Optuna)."""
    spec = parse_spec(_doc({"gains.learn_gain": {"choices": CHOICES}}, sampler="grid"))
    ts = parse_tune(spec)
    base = [evaluate(p) for p in _conditions(spec, "sac", [])]
    out = {}
    for L in CHOICES:
        rows = [evaluate(p) for p in _conditions(spec, "mip", [f"gains.learn_gain={L!r}"])]
        out[L] = _judge(rows, base, ts)
    return out


def test_grid_tune_finds_the_brute_force_optimum_and_writes_a_loadable_preset(client2, brute, tmp_path):
    best_L = min(brute, key=lambda L: brute[L][0])
    assert best_L == 2.0  # the dead-beat gain of the learning law (module docstring)
    spec = parse_spec(_doc({"gains.learn_gain": {"choices": CHOICES}}, sampler="grid", n_trials=100))
    res = tune(spec, tmp_path, client=client2)
    assert res.completed == len(CHOICES)  # a grid has only so many candidates
    assert res.best["params"] == {"gains.learn_gain": 2.0}
    assert res.best["objective"] == pytest.approx(brute[2.0][0], rel=1e-12)  # bit-for-bit the same trials
    gains = load_gains_file(res.preset)
    assert gains["learn_gain"] == 2.0 and gains["k_s"] == 100.0 and gains["alpha"] == 100.0
    trials = pq.read_table(tmp_path / "tune_trials.parquet").to_pylist()
    assert sorted(t["gains.learn_gain"] for t in trials) == CHOICES
    for t in trials:
        assert t["objective"] == pytest.approx(brute[t["gains.learn_gain"]][0], rel=1e-12)
    assert (tmp_path / "tune.db").exists() and (tmp_path / "best_gains.evidence.json").exists()
    # the preset drives `simulate --gains-file`, and --set still overrides it
    import json

    from console.cli import main

    csv = tmp_path / "run.csv"
    assert main(["simulate", "--duration", "1.0", "--gains-file", str(res.preset), "--set", "gains.k_d=12", "--csv", str(csv)]) == 0
    used = json.loads((tmp_path / "run.csv.json").read_text())["gains"]
    assert used == {**gains, "k_d": 12.0}
    assert main(["simulate", "--duration", "1.0", "--gains-file", str(tmp_path / "none.toml"), "--csv", str(csv)]) == 2


def test_tpe_finds_the_interior_optimum_of_a_continuous_gain(client2, brute, tmp_path):
    spec = parse_spec(_doc({"gains.learn_gain": {"low": 0.1, "high": 4.0}}, n_trials=16, seed=1))
    res = tune(spec, tmp_path, client=client2)
    L = res.best["params"]["gains.learn_gain"]
    assert abs(L - 2.0) < 0.5, L
    assert res.best["objective"] <= 1.01 * brute[2.0][0]


def test_constraints_must_hold_on_every_condition(client2, brute, tmp_path):
    # peak |tau_h| ratios to SAC, per cycle and condition, measured directly
    ratios = {L: c[2] + 1.5 for L, (_, c) in brute.items()}
    cut = sorted(ratios.values())[len(ratios) // 2]
    spec = parse_spec(_doc({"gains.learn_gain": {"choices": CHOICES}}, sampler="grid", peak_ratio=cut))
    res = tune(spec, tmp_path / "a", client=client2)
    trials = pq.read_table(tmp_path / "a" / "tune_trials.parquet").to_pylist()
    for t in trials:
        assert t["feasible"] == (ratios[t["gains.learn_gain"]] <= cut)
    feasible = [L for L in CHOICES if ratios[L] <= cut]
    assert res.best["params"]["gains.learn_gain"] == min(feasible, key=lambda L: brute[L][0])
    spec = parse_spec(_doc({"gains.learn_gain": {"choices": CHOICES}}, sampler="grid", peak_ratio=0.5 * min(ratios.values())))
    res = tune(spec, tmp_path / "b", client=client2)
    assert res.best is None and res.preset is None and not (tmp_path / "b" / "best_gains.toml").exists()


def test_candidates_that_cannot_run_use_up_the_budget_and_give_no_preset(client2, tmp_path):
    spec = parse_spec(_doc({"gains.k_s": {"choices": [5000.0, 6000.0]}}, sampler="grid"))  # above Gains.k_s's 2000
    res = tune(spec, tmp_path, client=client2)
    assert res.best is None and res.completed == 0 and res.preset is None


def test_tune_resumes_from_its_sqlite_storage(client2, tmp_path):
    params = {"gains.learn_gain": {"low": 0.1, "high": 4.0}}
    first = tune(parse_spec(_doc(params, sampler="random", n_trials=2)), tmp_path, client=client2)
    again = tune(parse_spec(_doc(params, sampler="random", n_trials=4)), tmp_path, client=client2)
    assert (first.completed, again.completed) == (2, 4)
    assert pq.read_table(tmp_path / "tune_trials.parquet").num_rows == 4


@pytest.mark.parametrize(
    ("tune_table", "field"),
    [
        ({"objective": "speed", "params": {"gains.k_s": {"low": 1.0, "high": 2.0}}}, "[tune].objective"),
        ({"params": {}}, "[tune.params]"),
        ({"params": {"gains.k_q": {"low": 1.0, "high": 2.0}}}, "[tune.params].'gains.k_q'"),
        ({"params": {"gains.k_s": {"low": 1.0, "high": 2.0}}, "sampler": "grid"}, "[tune.params].'gains.k_s'"),
        ({"params": {"model_error": {"low": 0.0, "high": 0.2}}}, "[tune.params].'model_error'"),
    ],
)
def test_tune_spec_errors_name_the_key(tune_table, field):
    doc = {"study": {}, "tune": tune_table}
    with pytest.raises(ParameterError) as e:
        parse_tune(parse_spec(doc))
    assert e.value.field == field

"""Robust tuning of the gains: Optuna ask/tell over a *set* of conditions, evaluated on Dask.

The study file's [study]/[grid]/[random] tables define the conditions (every
point of the sweep they describe: pilots x model errors x sensing x seeds); a
``[tune]`` table says what to tune::

    [tune]
    objective = "tau_h_rms"     # a results.parquet figure, minimised
    aggregate = "mean"          # mean | max over the conditions
    controller = "mip"          # the controller being tuned
    n_trials = 40               # completed trials wanted (resuming counts the earlier ones)
    parallel = 2                # trials in flight at once (default: the number of workers)
    sampler = "tpe"             # tpe | random | grid (grid: every param has choices)
    seed = 0
    peak_ratio = 1.5            # per-cycle peak |tau_h| <= peak_ratio x SAC's, on every condition

    [tune.params]               # the search space: any --set key
    "gains.k_s" = {low = 20.0, high = 400.0, log = true}
    "gains.alpha" = {choices = [30.0, 100.0, 300.0]}

A candidate is *feasible* when on every condition it ran, ended without a
fault, saturated the torque on no more ticks than SAC did there, and its
per-cycle peak |tau_h| stayed within ``peak_ratio`` times SAC's (SAC at the
study's own settings, run once per condition). The best feasible candidate is
written to ``DIR/best_gains.toml`` with its evidence in ``DIR/best_gains.evidence.json``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from backend.params import ParameterError

from ._runner import evaluate, local_client
from ._spec import StudySpec, make_point
from ._trial import check_set_key, gains_of

__all__ = ["TuneSpec", "parse_tune", "tune", "TuneResult", "load_gains_file"]

_AGG = {"mean": lambda xs: float(np.mean(xs)), "max": lambda xs: float(np.max(xs))}
_OBJECTIVES = ("rmse", "mae", "mse", "nmse", "rmse_steady", "tau_h_rms", "tau_h_rms_steady", "tau_h_peak")


@dataclass(frozen=True)
class TuneSpec:
    """The validated [tune] table."""

    objective: str
    aggregate: str
    controller: str
    n_trials: int
    parallel: int | None
    sampler: str
    seed: int
    peak_ratio: float
    params: dict[str, dict]


def parse_tune(spec: StudySpec) -> TuneSpec:
    """Validate ``spec.tables["tune"]``; raises ParameterError naming the key and the allowed values."""
    t = spec.tables.get("tune")
    if not isinstance(t, dict):
        raise ParameterError("[tune]", t, "a table with objective, n_trials and [tune.params]")
    allowed = {"objective", "aggregate", "controller", "n_trials", "parallel", "sampler", "seed", "peak_ratio", "params"}
    for k in t:
        if k not in allowed:
            raise ParameterError(f"[tune].{k}", t[k], "one of " + ", ".join(sorted(allowed)))
    ts = TuneSpec(
        objective=t.get("objective", "tau_h_rms"),
        aggregate=t.get("aggregate", "mean"),
        controller=t.get("controller", "mip"),
        n_trials=t.get("n_trials", 20),
        parallel=t.get("parallel"),
        sampler=t.get("sampler", "tpe"),
        seed=t.get("seed", 0),
        peak_ratio=t.get("peak_ratio", 1.5),
        params=dict(t.get("params", {})),
    )
    _choice("[tune].objective", ts.objective, _OBJECTIVES)
    _choice("[tune].aggregate", ts.aggregate, tuple(_AGG))
    _choice("[tune].controller", ts.controller, ("mip", "sac"))
    _choice("[tune].sampler", ts.sampler, ("tpe", "random", "grid"))
    if not isinstance(ts.n_trials, int) or not 1 <= ts.n_trials <= 100000:
        raise ParameterError("[tune].n_trials", ts.n_trials, "an integer in [1, 100000]")
    if ts.parallel is not None and (not isinstance(ts.parallel, int) or not 1 <= ts.parallel <= 1024):
        raise ParameterError("[tune].parallel", ts.parallel, "an integer in [1, 1024]")
    if not isinstance(ts.peak_ratio, (int, float)) or not 0 < ts.peak_ratio <= 100:
        raise ParameterError("[tune].peak_ratio", ts.peak_ratio, "a number in (0, 100]")
    if not ts.params:
        raise ParameterError("[tune.params]", ts.params, "at least one --set key to tune")
    if "controller" in spec.grid or "controller" in spec.random:
        raise ParameterError("[grid].controller", spec.grid.get("controller"), "absent in a tuning study ([tune].controller names it)")
    for k, r in ts.params.items():
        where = f"[tune.params].{k!r}"
        try:
            check_set_key(k)
        except ParameterError as exc:
            raise ParameterError(where, k, exc.allowed) from None
        if k in spec.grid or k in spec.random:
            raise ParameterError(where, k, "a key not also a condition in [grid]/[random]")
        if isinstance(r, dict) and set(r) == {"choices"} and isinstance(r["choices"], list) and r["choices"]:
            continue
        if not isinstance(r, dict) or not {"low", "high"} <= set(r) or set(r) - {"low", "high", "log"}:
            raise ParameterError(where, r, "{low = .., high = .., log = true|false} or {choices = [..]}")
        if not (isinstance(r["low"], (int, float)) and isinstance(r["high"], (int, float)) and r["low"] < r["high"]):
            raise ParameterError(f"{where}.low/high", (r["low"], r["high"]), "numbers with low < high")
        if r.get("log") and r["low"] <= 0:
            raise ParameterError(f"{where}.low", r["low"], "> 0 with log = true")
        if ts.sampler == "grid":
            raise ParameterError(where, r, "{choices = [..]} with sampler = 'grid'")
    return ts


def _choice(where: str, v: Any, options: tuple) -> None:
    if v not in options:
        raise ParameterError(where, v, "one of " + ", ".join(repr(o) for o in options))


@dataclass
class TuneResult:
    """What a tuning run did."""

    best: dict[str, Any] | None
    """{"number", "params", "objective", "conditions"} of the best feasible trial, or None."""
    completed: int
    feasible: int
    preset: Path | None
    wall_s: float


def _distributions(ts: TuneSpec) -> dict:
    from optuna.distributions import CategoricalDistribution, FloatDistribution

    return {
        k: CategoricalDistribution(r["choices"]) if "choices" in r else FloatDistribution(float(r["low"]), float(r["high"]), log=bool(r.get("log", False)))
        for k, r in ts.params.items()
    }


def _sampler(ts: TuneSpec):
    import optuna

    if ts.sampler in ("grid", "random"):  # grid: every candidate is enqueued (see _enqueue_grid)
        return optuna.samplers.RandomSampler(seed=ts.seed)
    # constraints reach TPE through Trial.set_constraint (Optuna >= 5)
    return optuna.samplers.TPESampler(seed=ts.seed, n_startup_trials=min(10, max(2, ts.n_trials // 4)))


def _conditions(spec: StudySpec, controller: str, extra: list[str]) -> list[dict]:
    st = {**spec.study, "controller": controller, "set": [*spec.study["set"], *extra]}
    return [make_point(st, p["params"], p["seed"]) for p in spec.points()]


def _judge(rows: list[dict], base: list[dict], ts: TuneSpec) -> tuple[float, tuple[float, float, float]]:
    """(objective, constraints) of one candidate; constraints <= 0 means feasible."""
    if any(r["error"] is not None for r in rows):
        return math.inf, (1.0, 1.0, 1.0)
    obj = _AGG[ts.aggregate]([r[ts.objective] for r in rows])
    faults = float(sum(r["fault"] is not None for r in rows))
    sat = max(float(r["saturated_ticks"] - b["saturated_ticks"]) for r, b in zip(rows, base))
    worst = 0.0
    for r, b in zip(rows, base):
        n = min(len(r["cycle_tau_h_peak"]), len(b["cycle_tau_h_peak"]))
        ratios = [p / max(q, 1e-12) for p, q in zip(r["cycle_tau_h_peak"][:n], b["cycle_tau_h_peak"][:n])] or [r["tau_h_peak"] / max(b["tau_h_peak"], 1e-12)]
        worst = max(worst, max(ratios))
    return obj, (faults, sat, worst - ts.peak_ratio)


def tune(
    spec: StudySpec,
    out: str | Path,
    *,
    client: Any | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    log: Callable[[str], None] | None = None,
) -> TuneResult:
    """Run (or resume) the tuning study of ``spec`` in ``out`` (``out/tune.db``, SQLite)."""
    import contextlib

    import optuna
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    ts = parse_tune(spec)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    say = log or (lambda s: None)
    study = optuna.create_study(
        study_name=spec.name, storage=f"sqlite:///{out / 'tune.db'}", load_if_exists=True, direction="minimize", sampler=_sampler(ts)
    )
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):  # left by an interrupted run
        study.tell(t.number, state=TrialState.FAIL)
    dists = _distributions(ts)
    n_trials = ts.n_trials
    if ts.sampler == "grid":  # a grid has only so many candidates
        n_trials = min(n_trials, _enqueue_grid(study, ts))
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(local_client(scheduler=scheduler, workers=workers))
        parallel = ts.parallel or max(1, len(client.scheduler_info().get("workers", {})))
        base_points = _conditions(spec, "sac", [])
        base = client.gather(client.map(evaluate, base_points, pure=False))
        bad = [b for b in base if b["error"] is not None]
        if bad:
            raise ParameterError("SAC baseline", bad[0]["error"], "conditions that run (check [study]/[grid])")
        failed = 0  # trials of this run whose points did not all run: they use up the budget too
        while True:
            done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) + failed
            if done >= n_trials:
                break
            batch = [study.ask(dists) for _ in range(min(parallel, n_trials - done))]
            jobs = []
            for trial in batch:
                extra = [f"{k}={v!r}" for k, v in trial.params.items()]
                pts = _conditions(spec, ts.controller, extra)
                jobs.append((trial, pts, client.map(evaluate, pts, pure=False)))
            for trial, pts, futs in jobs:
                rows = client.gather(futs)
                obj, cons = _judge(rows, base, ts)
                trial.set_user_attr("constraints", list(cons))
                for name, c in zip(("faults", "saturation", "peak"), cons):
                    trial.set_constraint(name, c)
                trial.set_user_attr("feasible", all(c <= 0 for c in cons))
                for m in ("rmse", "rmse_steady", "tau_h_rms", "tau_h_peak"):
                    vals = [r[m] for r in rows if r[m] is not None]
                    trial.set_user_attr(m, _AGG[ts.aggregate](vals) if len(vals) == len(rows) else None)
                study.tell(trial, obj if math.isfinite(obj) else None, state=TrialState.COMPLETE if math.isfinite(obj) else TrialState.FAIL)
                say(f"trial {trial.number}: {ts.objective} {obj:.4g}, {'feasible' if all(c <= 0 for c in cons) else 'infeasible'} {dict(trial.params)}")
                if math.isfinite(obj):
                    _keep_evidence(out, {trial.number: (rows, pts)})
                else:
                    failed += 1
                    say(f"trial {trial.number} failed: {next(r['error'] for r in rows if r['error'])}")
    from ._tune_out import write_outputs

    best, feasible, preset = write_outputs(spec, ts, study, base, base_points, out)
    completed = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    return TuneResult(best, completed, feasible, preset, time.perf_counter() - t0)


def _enqueue_grid(study, ts: TuneSpec) -> int:
    """Enqueue every grid candidate not yet in the study; returns the grid's size.

    (Optuna's GridSampler calls ``study.stop()`` when the grid is exhausted, which
    the ask/tell interface does not allow; enqueued trials do the same job.)
    """
    import itertools

    from optuna.trial import TrialState

    keys = list(ts.params)
    seen = {tuple(t.params.get(k) for k in keys) for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.WAITING))}
    seen |= {tuple(t.system_attrs.get("fixed_params", {}).get(k) for k in keys) for t in study.get_trials(deepcopy=False, states=(TrialState.WAITING,))}
    combos = list(itertools.product(*(ts.params[k]["choices"] for k in keys)))
    for c in combos:
        if c not in seen:
            study.enqueue_trial(dict(zip(keys, c)))
    return len(combos)


def _keep_evidence(out: Path, trial_rows: dict[int, tuple[list[dict], list[dict]]]) -> None:
    """Append each trial's per-condition rows to ``out/tune_points.jsonl`` (the evidence of any trial)."""
    with open(out / "tune_points.jsonl", "a") as f:
        for number, (rows, pts) in trial_rows.items():
            for r, p in zip(rows, pts):
                f.write(json.dumps({"trial": number, "condition": p["params"], "seed": p["seed"], **{k: v for k, v in r.items() if k not in p["params"]}}) + "\n")


def load_gains_file(path: str | Path) -> dict[str, float]:
    """The ``[gains]`` table of a preset file written by ``mipexo tune`` (validated as Gains)."""
    import tomllib

    try:
        doc = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ParameterError("--gains-file", str(path), "an existing preset file (TOML with a [gains] table)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("--gains-file", str(path), "valid TOML", str(exc)) from None
    gains = doc.get("gains")
    if not isinstance(gains, dict):
        raise ParameterError("[gains]", gains, f"a table of gains in {path}")
    return gains_of([f"gains.{k}={v!r}" for k, v in gains.items()])

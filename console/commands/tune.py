"""``mipexo tune SPEC.toml``: robust tuning of the gains over a set of conditions (Optuna on Dask)."""

from __future__ import annotations

import argparse
import shutil
import sys

from .sweep import add_cluster_arguments, load

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_cluster_arguments(p)


def run(args: argparse.Namespace) -> int:
    from backend.params import ParameterError

    from console.study import parse_tune, tune

    try:
        spec, out = load(args)
        ts = parse_tune(spec)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(args.spec, out / "spec.toml")
    n_cond = len(spec.points())
    print(f"tuning {', '.join(ts.params)} of {ts.controller} for the {ts.aggregate} {ts.objective} over {n_cond} conditions -> {out}", file=sys.stderr)
    try:
        res = tune(spec, out, scheduler=args.scheduler, workers=args.workers, log=lambda s: print(s, file=sys.stderr))
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if res.best is None:
        print(f"{res.completed} trials, none feasible on every condition: no preset written (see {out / 'tune_trials.parquet'})")
        return 1
    print(
        f"{res.completed} trials ({res.feasible} feasible), {res.wall_s:.1f} s; best trial {res.best['number']}: "
        + ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in res.best["params"].items())
        + f", {ts.objective} {res.best['objective']:.4g} -> {res.preset}"
    )
    return 0

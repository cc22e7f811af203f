"""``mipexo sweep SPEC.toml``: every point of a study on Dask -> ``DIR/results.parquet``."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

__all__ = ["add_arguments", "run", "add_cluster_arguments"]


def add_cluster_arguments(p: argparse.ArgumentParser) -> None:
    """--out, --scheduler, --workers (shared by ``sweep`` and ``tune``)."""
    p.add_argument("spec", metavar="SPEC.toml", help="the study file (docs/STUDIES.md)")
    p.add_argument("--out", metavar="DIR", help="study folder (default: studies/NAME, NAME from the spec)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://HOST:8786 (default: a LocalCluster on 127.0.0.1)")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="LocalCluster worker processes (default: one per core)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_cluster_arguments(p)
    p.add_argument("--resume", action="store_true", help="keep DIR/results.parquet and run only the points missing from it (or that failed)")


def load(args: argparse.Namespace):
    """(spec, out dir) from the arguments; raises ParameterError on a bad spec or option."""
    from backend.params import ParameterError

    from console.study import load_spec

    spec = load_spec(args.spec)
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise ParameterError("--workers", args.workers, "an integer in [1, 1024]")
    if args.workers is not None and args.scheduler:
        raise ParameterError("--workers", args.workers, "absent with --scheduler (the cluster has its own workers)")
    return spec, Path(args.out) if args.out else Path("studies") / spec.name


def run(args: argparse.Namespace) -> int:
    from backend.params import ParameterError

    from console.study import Progress, run_study

    try:
        spec, out = load(args)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if (out / "results.parquet").exists() and not args.resume:
        print(f"error: {out / 'results.parquet'} exists: pass --resume to complete it, or choose another --out", file=sys.stderr)
        return 2
    n = len(spec.points())
    print(f"study {spec.name!r}: {n} points ({' x '.join(f'{k}[{len(v)}]' for k, v in spec.axes.items()) or '1'} x seeds[{len(spec.study['seeds'])}]) -> {out}", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(args.spec, out / "spec.toml")  # the study file beside its table ([report] defaults, provenance)
    bar = Progress(n)
    res = run_study(spec, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume, progress=lambda i, bad: bar.step(bad))
    bar.close()
    print(
        f"{res.ran} points ran ({res.failed} failed, recorded with their error), {res.skipped} already in the table, "
        f"{res.wall_s:.1f} s -> {res.path}" + ("; interrupted: finished rows kept, --resume completes it" if res.interrupted else "")
    )
    if res.interrupted:
        return 130
    return 1 if res.failed else 0

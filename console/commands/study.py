"""``mipexo study report DIR``: the pictures of a sweep or tuning study, and one HTML page."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="study_command", metavar="SUBCOMMAND", required=True)
    r = sub.add_parser("report", help="PNGs and one self-contained HTML page (no CDN) of a study folder")
    r.add_argument("dir", metavar="DIR", help="the study folder (results.parquet and/or tune_trials.parquet)")
    r.add_argument("--x", help="heatmap x axis: a varied key (default: the first numeric one other than model_error)")
    r.add_argument("--y", help="heatmap y axis (default: the second)")
    r.add_argument("--facet", help="one heatmap panel per value of this key (default: model_error)")
    r.add_argument("--curve", help="one curve per value of this key against model error (default: a plot per varied key)")
    r.add_argument("--points", metavar="ID,ID", help="point_ids whose per-cycle learning curves to draw (default: best, worst, SAC)")
    r.add_argument("--metric", help="tracking figure of the ratio heatmap and curves (default: the spec's [report] metric, else rmse)")
    r.add_argument("--out", metavar="DIR", help="where the PNGs and report.html go (default: DIR/report)")


def run(args: argparse.Namespace) -> int:
    from backend.params import ParameterError

    from console.study import report

    try:
        rep = report(
            args.dir, x=args.x, y=args.y, facet=args.facet, curve=args.curve, metric=args.metric,
            points=args.points.split(",") if args.points else None, out=args.out,
        )
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for name, cap in rep.captions.items():
        print(f"{name}: {cap}")
    print(f"-> {rep.html}")
    return 0

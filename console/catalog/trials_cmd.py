"""``mipexo trials list|show|export|report``: the trial catalogue from the command line.

``list --json`` prints a list of objects with at least ``id, subject, session,
controller, leg, status, duration, rmse, tau_h_rms, rrd`` (``status`` is
``running``, ``done`` or ``interrupted``; ``rrd`` the recording's path or null).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from pathlib import Path

__all__ = ["add_arguments", "run", "list_rows", "open_catalog"]

LIST_KEYS = ("id", "subject", "session", "controller", "leg", "status", "duration", "rmse", "tau_h_rms", "rrd")
EXTRA_KEYS = ("pilot", "predictor", "plant", "started", "stopped", "tau_h_peak", "controllers", "predictor_start", "gain_preset", "stop_reason", "notes")
METRIC_KEYS = ("mae", "mse", "nmse", "rmse_steady", "tau_h_rms_steady", "sac_over_mip_rmse")


def _catalog_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--catalog", default="recordings/catalog.sqlite", metavar="PATH", help="the catalogue (default: recordings/catalog.sqlite, where `mipexo serve` keeps it)")


def action(sub, name: str, help_text: str, *, positional: str | None = None) -> argparse.ArgumentParser:
    """One ``ACTION`` subcommand with ``--catalog`` (and a positional, e.g. ``id``)."""
    q = sub.add_parser(name, help=help_text)
    if positional:
        q.add_argument(positional)
    _catalog_arg(q)
    return q


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    ls = action(sub, "list", "trials, newest first")
    ls.add_argument("--json", action="store_true", help="a JSON list of objects instead of a table")
    for q in (ls, ex := action(sub, "export", "all (filtered) trials as CSV or Parquet, one row per trial")):
        q.add_argument("--subject", default=None, help="subject id or code")
        q.add_argument("--session", type=int, default=None)
        q.add_argument("--date", default=None, help="YYYY-MM-DD")
        q.add_argument("--controller", choices=("mip", "sac"), default=None)
        q.add_argument("--status", choices=("running", "done", "interrupted"), default=None)
        q.add_argument("--sort", default="started", help="started, duration, rmse, tau_h_rms, tau_h_peak, id, controller, status")
    ex.add_argument("--format", choices=("csv", "parquet"), default="csv")
    ex.add_argument("--out", default=None, metavar="PATH", help="output file (CSV: default stdout; Parquet: required)")
    action(sub, "show", "one trial: row, files, gain changes, events (JSON)", positional="id")
    rp = action(sub, "report", "a PNG and HTML report of one trial", positional="id")
    rp.add_argument("--out", default=None, metavar="STEM", help="output path without suffix (default: ./<ID>.report)")
    rp.add_argument("--format", choices=("html", "png", "both"), default="both")


def open_catalog(path: str):
    """The catalogue at ``path`` (never created here); SystemExit with the reason otherwise."""
    from . import Catalog, CatalogError

    if not Path(path).is_file():
        raise SystemExit(f"mipexo: no trial catalogue at {path} (pass --catalog PATH; `mipexo serve` creates one in its recordings folder)")
    try:
        return Catalog(path)
    except CatalogError as exc:
        raise SystemExit(f"mipexo: {exc}") from None


def _rrd(t: dict, cat) -> str | None:
    for f in cat.files(t["id"]):
        if f["kind"] == "rrd":
            return f["path"]
    return None


def list_rows(cat, **filters) -> list[dict]:
    """The ``trials list --json`` objects."""
    out = []
    for t in cat.trials(**filters):
        row = {k: t.get(k) for k in LIST_KEYS if k not in ("session", "rrd")}
        row["session"] = t.get("session_id")
        row["rrd"] = _rrd(t, cat)
        row.update({k: t.get(k) for k in EXTRA_KEYS})
        m = t.get("metrics") or {}
        row.update({k: m.get(k) for k in METRIC_KEYS})
        row["cycles"] = len(m.get("cycles", []))
        out.append({k: row[k] for k in LIST_KEYS} | {k: v for k, v in row.items() if k not in LIST_KEYS})
    return out


def _filters(args) -> dict:
    return {k: getattr(args, k) for k in ("subject", "session", "date", "controller", "status")} | {"sort": args.sort}


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else "-"
    return str(v)


def run(args: argparse.Namespace) -> int:
    from backend.params import ParameterError

    cat = open_catalog(args.catalog)
    try:
        if args.action == "list":
            rows = list_rows(cat, **_filters(args))
            if args.json:
                print(json.dumps(rows, indent=2))
                return 0
            cols = ("id", "subject", "session", "controller", "leg", "status", "duration", "rmse", "tau_h_rms")
            table = [cols] + [tuple(_fmt(r[c]) for c in cols) for r in rows]
            widths = [max(len(r[i]) for r in table) for i in range(len(cols))]
            for r in table:
                print("  ".join(x.ljust(w) for x, w in zip(r, widths)))
            return 0
        if args.action == "show":
            try:
                print(json.dumps(cat.trial(args.id), indent=2, default=str))
            except KeyError as exc:
                print(f"mipexo trials show: {exc.args[0]}", file=sys.stderr)
                return 2
            return 0
        if args.action == "export":
            return _export(cat, args)
        return _report(cat, args)
    except ParameterError as exc:
        print(f"mipexo trials: {exc}", file=sys.stderr)
        return 2
    finally:
        cat.close()


def _export(cat, args) -> int:
    rows = list_rows(cat, **_filters(args))
    for r in rows:
        r["controllers"] = "+".join(r["controllers"] or [])
    keys = list(rows[0]) if rows else list(LIST_KEYS)
    if args.format == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not args.out:
            print("mipexo trials export --format parquet needs --out PATH", file=sys.stderr)
            return 2
        pq.write_table(pa.Table.from_pylist(rows) if rows else pa.table({k: [] for k in keys}), args.out)
        print(f"{len(rows)} trials -> {args.out}", file=sys.stderr)
        return 0
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    if args.out:
        Path(args.out).write_text(buf.getvalue())
        print(f"{len(rows)} trials -> {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(buf.getvalue())
    return 0


def _report(cat, args) -> int:
    from ._report import write_report
    from ._rrd import read_trial

    try:
        t = cat.trial(args.id)
    except KeyError as exc:
        print(f"mipexo trials report: {exc.args[0]}", file=sys.stderr)
        return 2
    rrds = [f["path"] for f in t["files"] if f["kind"] == "rrd" and Path(f["path"]).is_file()]
    if not rrds:
        print(f"mipexo trials report: trial {args.id} has no recording on disk", file=sys.stderr)
        return 2
    data = read_trial(rrds)
    formats = ("html", "png") if args.format == "both" else (args.format,)
    for p in write_report(t, data, args.out or f"{args.id}.report", formats=formats):
        print(p)
    return 0

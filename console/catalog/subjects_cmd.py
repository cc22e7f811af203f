"""``mipexo subjects list|add|show|update``: the subjects of a trial catalogue.

A subject is a lab code and, where known, a name, body mass and segment
lengths -- no other personal data (docs/CATALOG.md).
"""

from __future__ import annotations

import argparse
import json
import sys

from ._store import SUBJECT_FIELDS
from .trials_cmd import _fmt, action

__all__ = ["add_arguments", "run"]


def _measures(p: argparse.ArgumentParser) -> None:
    p.add_argument("--name", default=None, help="optional; leave out for pseudonymous studies")
    p.add_argument("--notes", default=None)
    for k, (lo, hi, unit) in SUBJECT_FIELDS.items():
        p.add_argument("--" + k.replace("_", "-"), dest=k, type=float, default=None, help=f"[{unit}] in ({lo:g}, {hi:g})")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    action(sub, "list", "subjects with their trial counts").add_argument("--json", action="store_true")
    _measures(action(sub, "add", "add a subject (CODE: a lab code, e.g. S07)", positional="code"))
    action(sub, "show", "one subject, its sessions and trials (JSON)", positional="code")
    _measures(action(sub, "update", "change a subject's name, notes or measures", positional="code"))


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from backend.params import ParameterError

    from . import Catalog, CatalogError

    if args.action != "add" and not Path(args.catalog).is_file():
        print(f"mipexo subjects: no trial catalogue at {args.catalog} (pass --catalog PATH)", file=sys.stderr)
        return 2
    try:
        cat = Catalog(args.catalog)
    except CatalogError as exc:
        print(f"mipexo subjects: {exc}", file=sys.stderr)
        return 2
    measures = {k: getattr(args, k, None) for k in SUBJECT_FIELDS}
    try:
        if args.action == "list":
            rows = cat.subjects()
            if args.json:
                print(json.dumps(rows, indent=2))
            else:
                for s in rows:
                    print("  ".join(_fmt(s[k]) for k in ("id", "code", "name", "mass_kg", "height_m", "trials")))
        elif args.action == "add":
            print(json.dumps(cat.add_subject(args.code, name=args.name, notes=args.notes or "", **measures), indent=2))
        elif args.action == "update":
            print(json.dumps(cat.update_subject(args.code, name=args.name, notes=args.notes, **measures), indent=2))
        else:
            s = cat.subject(args.code)
            s["sessions"] = cat.sessions(subject=s["id"])
            s["trials"] = [t["id"] for t in cat.trials(subject=s["id"])]
            print(json.dumps(s, indent=2))
        return 0
    except ParameterError as exc:
        print(f"mipexo subjects: {exc}", file=sys.stderr)
        return 2
    except KeyError as exc:
        print(f"mipexo subjects: {exc.args[0]}", file=sys.stderr)
        return 2
    finally:
        cat.close()

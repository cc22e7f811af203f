"""The ``mipexo`` command line.

Each subcommand lives in its own module and is imported only when used, so a
missing optional piece (a browser, a CAN driver) breaks only its own command.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> module defining ``add_arguments(parser)`` and ``run(args) -> int``
COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("console.commands.serve", "run the operator console (engine process + viser view + HTTP API), 127.0.0.1 by default"),
    "simulate": ("console.commands.simulate", "run one offline trial and write a CSV (and .rrd)"),
    "reproduce": ("console.commands.reproduce", "reproduce the paper's Table 1 (or Table 2 with --hualex)"),
    "robustness": ("console.commands.robustness", "SAC vs MIP on a seeded suite of unseen gaits, sensing and model errors"),
    "bench": ("console.commands.bench", "measure tick cost, offline speed (--live, --can: live and CAN paths)"),
    "replay": ("console.commands.replay", "open a recorded .rrd in the Rerun viewer"),
    "rig-emulator": ("console.commands.rig_emulator", "run the simulated leg behind the CAN protocol"),
    "trials": ("console.catalog.trials_cmd", "the trial catalogue: list, show, export (CSV/Parquet), report"),
    "subjects": ("console.catalog.subjects_cmd", "the subjects of the trial catalogue: list, add, show, update"),
    "sweep": ("console.commands.sweep", "run a study's points (grid x random x seeds) on Dask into DIR/results.parquet"),
    "tune": ("console.commands.tune", "tune gains with Optuna over a set of conditions, under safety constraints"),
    "study": ("console.commands.study", "study tools: `study report DIR` draws a study's PNGs and one HTML page"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mipexo", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:  # keep the other commands usable
            p.set_defaults(_missing=f"mipexo {name} is unavailable: {exc}")
            continue
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "_missing", None):
        print(args._missing, file=sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

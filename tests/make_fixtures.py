"""Regenerate the regression fixtures of ``tests/test_regression.py``.

    PYTHONPATH=. python -m tests.make_fixtures

writes ``tests/data/reproduce.json`` (``mipexo reproduce --json``) and
``tests/data/reproduce_hualex.json`` (``mipexo reproduce --hualex --json``) from
the code as it is now.  Run it only when a change is *meant* to move the
numbers (a new predictor, a corrected model), and say so in the commit: the
test then guards the new figures.  Wall-clock times are left out.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
TABLE1 = DATA / "reproduce.json"
HUALEX = DATA / "reproduce_hualex.json"


def table1() -> dict:
    """``mipexo reproduce``'s document (Table 1), single process, deterministic."""
    from console.commands.reproduce import reproduce

    return reproduce("measured", jobs=1)


def hualex(speeds=None) -> dict:
    """``mipexo reproduce --hualex``'s document (Table 2 / Fig. 11) at ``speeds`` (default: all five)."""
    from console.commands.two_link import hualex_study
    from sim.two_link import HUALEX_SPEEDS

    return hualex_study(tuple(speeds or HUALEX_SPEEDS), jobs=1)


def _write(path: Path, doc: dict) -> None:
    doc = {k: v for k, v in doc.items() if k != "wall_seconds"}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    print(f"wrote {path}", file=sys.stderr)


def main() -> int:
    _write(TABLE1, table1())
    _write(HUALEX, hualex())
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Regression: ``mipexo reproduce`` and ``reproduce --hualex`` give the figures in tests/data/, to 1e-9 relative.

What it guards: a change that is meant to leave the physics and the controllers
alone (a restructure, the joint-generic plant/engine/log/metrics, a faster tick)
must not move a single published number — Table 1 (every condition, controller,
metric and per-cycle figure) and the HUALEX study (per joint, per speed).  The
keys of both JSON documents are contracts too: the test fails on a key added,
lost or renamed.  Free text (notes) is not compared.

When a change is *meant* to move the numbers (a new predictor, a corrected
model), regenerate the fixtures with one command and say so in the commit:

    PYTHONPATH=. python -m tests.make_fixtures

The fixtures were first written from main 49e350f (``reproduce --json`` and
``reproduce --hualex --json``) and matched it exactly.
"""

from __future__ import annotations

import json
import math

import pytest

from tests.make_fixtures import HUALEX, TABLE1, hualex, table1

REL = 1e-9
ABS = 1e-300  # zero stays zero


def _leaves(x, path=""):
    if isinstance(x, dict):
        yield path + "{}", tuple(sorted(x))
        for k, v in x.items():
            yield from _leaves(v, f"{path}/{k}")
    elif isinstance(x, list):
        yield path + "[]", len(x)
        for i, v in enumerate(x):
            yield from _leaves(v, f"{path}[{i}]")
    elif isinstance(x, (bool, type(None))) or isinstance(x, (int, float)):
        yield path, x
    # strings (notes, names) are not compared


def _compare(got: dict, want: dict) -> list[str]:
    g, w = dict(_leaves(got)), dict(_leaves(want))
    bad = [f"{k}: missing" for k in w if k not in g] + [f"{k}: unexpected" for k in g if k not in w]
    for k, wv in w.items():
        if k not in g:
            continue
        gv = g[k]
        if isinstance(wv, float) and isinstance(gv, (int, float)) and not isinstance(gv, bool):
            if math.isnan(wv) and math.isnan(gv):
                continue
            if not math.isclose(gv, wv, rel_tol=REL, abs_tol=ABS):
                bad.append(f"{k}: {gv!r} != {wv!r} (rel {abs(gv - wv) / max(abs(wv), 1e-300):.1e})")
        elif gv != wv:
            bad.append(f"{k}: {gv!r} != {wv!r}")
    return bad


def _strip(doc: dict) -> dict:
    return json.loads(json.dumps({k: v for k, v in doc.items() if k != "wall_seconds"}, default=float))


def test_reproduce_table1_matches_fixture():
    bad = _compare(_strip(table1()), json.loads(TABLE1.read_text()))
    assert not bad, f"{len(bad)} figures of `mipexo reproduce` moved:\n" + "\n".join(bad[:30])


@pytest.mark.slow
def test_reproduce_hualex_matches_fixture_at_slowest_and_fastest_speed():
    want = json.loads(HUALEX.read_text())
    got = _strip(hualex((0.4, 1.2)))
    rows = {r["speed"]: r for r in want["rows"]}
    assert [r["speed"] for r in got["rows"]] == [0.4, 1.2]
    bad = []
    for r in got["rows"]:
        bad += [f"speed {r['speed']}: {b}" for b in _compare(r, rows[r["speed"]])]
    # the document's own keys and scalars (model error, cycles per run)
    assert sorted(got) == sorted(want)
    for k in ("model_error", "accel", "cycles_per_run"):
        assert got[k] == want[k]
    assert not bad, f"{len(bad)} figures of `mipexo reproduce --hualex` moved:\n" + "\n".join(bad[:30])

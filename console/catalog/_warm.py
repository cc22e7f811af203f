"""Gain presets and predictor warm starts as the live console uses them.

Warm start, generically: a trial's learned predictor state is a file of kind
``warm_start`` in the catalogue (any format the predictor writes; its size and
sha256 are kept).  The next trial of the same subject, leg and pilot kind is
offered the newest such file of a finished trial; the operator chooses, and the
trial row says ``predictor_start`` = ``warm`` (with ``warm_start_from``) or
``cold``.
"""

from __future__ import annotations

import math

from ._store import Catalog

__all__ = ["gain_preset_of", "warm_start_offer"]


def _same(a: dict, b: dict) -> bool:
    return set(a) == set(b) and all(math.isclose(float(a[k]), float(b[k]), rel_tol=1e-12, abs_tol=1e-12) for k in a)


def gain_preset_of(cat: Catalog, gains: dict, *, subject: int | None) -> str | None:
    """The name of a preset (the subject's first, then lab-wide) whose gains equal ``gains``, or None."""
    for p in cat.presets(subject=subject):
        if _same(p["gains"], gains):
            return p["name"]
    return None


def warm_start_offer(link, *, leg: str, pilot: str) -> dict | None:
    """The warm start the next trial of the active session's subject on ``leg`` with ``pilot`` is offered, or None."""
    cat = link.catalog
    if cat is None or link.active_session is None:
        return None
    subject = cat.session(link.active_session).get("subject_id")
    return cat.warm_start_for(subject=subject, leg=leg, pilot=pilot)

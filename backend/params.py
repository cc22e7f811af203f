"""Validated parameter records.

Every tunable number in mipexo lives in a frozen dataclass whose fields carry
their allowed range in ``dataclasses.field(metadata=...)``.  Construction
checks type, finiteness and range and raises :class:`ParameterError` naming the
field and the allowed range -- nothing is clamped silently.  The console builds
its pydantic models and slider limits from the same metadata, so the ranges
have exactly one source.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Iterator

__all__ = ["ParameterError", "param", "choice", "Validated", "spec"]


class ParameterError(ValueError):
    """A parameter is outside its allowed range or of the wrong type.

    Attributes:
        field: dotted name of the offending field, e.g. ``"Gains.alpha"``.
        allowed: human-readable allowed range, e.g. ``"(1, 1000]"``.
        value: the rejected value.
    """

    def __init__(self, field: str, value: Any, allowed: str, reason: str = "") -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        why = f" ({reason})" if reason else ""
        super().__init__(f"{field} = {value!r} is not allowed{why}: must be {allowed}")


def param(
    default: float | int | bool,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
    doc: str = "",
    live: bool = False,
) -> Any:
    """A numeric field with an allowed interval.

    Args:
        default: default value; its type (float, int or bool) is the field's type.
        lo, hi: interval ends (None: unbounded).
        lo_open, hi_open: exclude the end itself.
        unit: SI unit, shown in errors and in the console.
        doc: one line on what it is (and the paper's symbol / equation).
        live: the operator may change it during a trial (a slider).
    """
    kind = type(default)
    return dataclasses.field(
        default=default,
        metadata=dict(kind=kind, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, unit=unit, doc=doc, live=live),
    )


def choice(default: str, options: tuple[str, ...], *, doc: str = "") -> Any:
    """A string field restricted to ``options``."""
    return dataclasses.field(default=default, metadata=dict(kind=str, options=options, doc=doc, live=False))


def _interval(md: dict) -> str:
    lo, hi = md.get("lo"), md.get("hi")
    left = "(" if (lo is None or md.get("lo_open")) else "["
    right = ")" if (hi is None or md.get("hi_open")) else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    unit = f" {md['unit']}" if md.get("unit") else ""
    return f"in {left}{lo_s}, {hi_s}{right}{unit}"


def allowed_text(md: dict) -> str:
    """The allowed range of a field's metadata, as shown in errors."""
    if "options" in md:
        return "one of " + ", ".join(repr(o) for o in md["options"])
    kind = md["kind"]
    if kind is bool:
        return "a bool"
    prefix = "an integer " if kind is int else "a finite number "
    return prefix + _interval(md)


def check_value(owner: str, name: str, md: dict, value: Any) -> Any:
    """Check one value against a field's metadata; return it normalised (int -> float)."""
    fq = f"{owner}.{name}"
    kind = md["kind"]
    if "options" in md:
        if not isinstance(value, str) or value not in md["options"]:
            raise ParameterError(fq, value, allowed_text(md))
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ParameterError(fq, value, allowed_text(md), "wrong type")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(fq, value, allowed_text(md), "wrong type")
    if kind is int:
        if isinstance(value, float):
            if not value.is_integer():
                raise ParameterError(fq, value, allowed_text(md), "not an integer")
            value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(fq, value, allowed_text(md), "not finite")
    lo, hi = md.get("lo"), md.get("hi")
    if lo is not None and (value < lo or (md.get("lo_open") and value == lo)):
        raise ParameterError(fq, value, allowed_text(md))
    if hi is not None and (value > hi or (md.get("hi_open") and value == hi)):
        raise ParameterError(fq, value, allowed_text(md))
    return value


class Validated:
    """Mixin for frozen dataclasses whose fields were declared with :func:`param`/:func:`choice`."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if "kind" not in f.metadata:
                continue
            v = check_value(owner, f.name, dict(f.metadata), getattr(self, f.name))
            object.__setattr__(self, f.name, v)
        self._check()

    def _check(self) -> None:
        """Cross-field checks; override and raise ParameterError."""

    def replace(self, **changes: Any):
        """A validated copy with ``changes`` applied (unknown names raise ParameterError)."""
        names = {f.name for f in dataclasses.fields(self)}  # type: ignore[arg-type]
        for k in changes:
            if k not in names:
                raise ParameterError(f"{type(self).__name__}.{k}", changes[k], "a known field: " + ", ".join(sorted(names)))
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        """Build from a mapping; unknown keys raise ParameterError."""
        names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        for k in data:
            if k not in names:
                raise ParameterError(f"{cls.__name__}.{k}", data[k], "a known field: " + ", ".join(sorted(names)))
        return cls(**data)


def spec(cls_or_obj) -> Iterator[tuple[str, dict]]:
    """(name, metadata) of each declared field: for UIs and API schemas."""
    for f in dataclasses.fields(cls_or_obj):
        if "kind" in f.metadata:
            yield f.name, dict(f.metadata, default=f.default)

"""The study file (TOML): parsing, validation and expansion into points.

::

    [study]
    name = "weights"            # optional; default: the file's stem
    leg = "1dof"                # 1dof | two-link
    duration = 6.0              # simulated seconds per point, (0, 3600]
    seeds = [0, 1]              # sensor-noise seeds (sensors.seed); each point runs once per seed
    pilot = "sine"              # default pilot of every point
    preset = "rig_like"         # paper | rig_like (1dof)
    controller = "mip"          # defaults of the simulate options a point may vary
    model_error = 0.0
    predictor = "ilc"
    accel = "measured"
    rate = 1000.0               # control rate, Hz, [200, 2000]
    speed = 1.0                 # two-link: walking speed of the gait pilot, m/s
    set = ["predictor.gate=true"]   # fixed --set overrides of every point
    sample_seed = 0             # seed of the [random] draws

    [grid]                      # every combination of these lists
    controller = ["sac", "mip"]
    model_error = [0.0, 0.1, 0.2]
    "gains.k_s" = [50.0, 100.0]

    [random]                    # each key: n values drawn in [low, high] (log-uniform with log = true)
    "gains.alpha" = {low = 10.0, high = 500.0, n = 4, log = true}

Points are grid x random x seeds; the random keys are axes like the grid's
(each with its own n draws).  Each point carries a ``point_id``: a content hash
of everything that decides its result, so ``--resume`` and a changed spec agree.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from backend.params import ParameterError

from ._trial import LEGS, POINT_KEYS, check_set_key

__all__ = ["StudySpec", "load_spec", "parse_spec", "point_id"]

_STUDY_DEFAULTS: dict[str, Any] = {
    "leg": "1dof",
    "duration": 10.0,
    "seeds": [0],
    "pilot": "sine",
    "preset": "paper",
    "controller": "mip",
    "model_error": 0.0,
    "predictor": "ilc",
    "accel": "measured",
    "rate": 1000.0,
    "speed": 1.0,
    "set": [],
    "sample_seed": 0,
}
_CHOICES = {"leg": LEGS, "controller": ("mip", "sac"), "predictor": ("ilc", "paper"), "accel": ("measured", "implicit")}


@dataclass(frozen=True)
class StudySpec:
    """A validated study file."""

    name: str
    study: dict[str, Any]
    """The [study] table with defaults filled in."""
    grid: dict[str, list]
    random: dict[str, dict]
    tables: dict[str, Any] = field(default_factory=dict)
    """Every other top-level table (e.g. [tune]), unparsed."""

    @property
    def axes(self) -> dict[str, list]:
        """Grid keys then random keys -> their values (the random ones drawn once, deterministically)."""
        out = {k: list(v) for k, v in self.grid.items()}
        for k, r in self.random.items():
            out[k] = _draw(k, r, int(self.study["sample_seed"]))
        return out

    @property
    def keys(self) -> list[str]:
        """The varied keys, one column each in the table."""
        return [*self.grid, *self.random]

    def points(self) -> list[dict[str, Any]]:
        """Every point (grid x random x seeds) as {"params": {key: value}, "seed", "point_id", "config"}."""
        axes = self.axes
        names = list(axes)
        out = []
        for combo in itertools.product(*(axes[k] for k in names)):
            params = dict(zip(names, combo))
            for seed in self.study["seeds"]:
                out.append(make_point(self.study, params, int(seed)))
        return out


def make_point(study: dict[str, Any], params: dict[str, Any], seed: int) -> dict[str, Any]:
    """One point: the run config for ``_trial.run_point`` plus its params, seed and point_id."""
    config = {k: study[k] for k in ("leg", "duration", "rate", *POINT_KEYS)}
    sets = list(study["set"])
    for k, v in params.items():
        if k in POINT_KEYS:
            config[k] = v
        else:
            sets.append(f"{k}={_fmt(v)}")
    config["set"] = sets
    config["seed"] = seed
    return {"params": params, "seed": seed, "point_id": point_id(config), "config": config}


def point_id(config: dict[str, Any]) -> str:
    """16 hex digits of SHA-256 over the canonical JSON of a point's run config."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _draw(key: str, r: dict, sample_seed: int) -> list[float]:
    # one generator per key, seeded by the key's name: adding a key never changes another's draws
    h = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")
    rng = np.random.default_rng([sample_seed, h])
    u = rng.random(int(r["n"]))
    lo, hi = float(r["low"]), float(r["high"])
    if r.get("log", False):
        vals = np.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
    else:
        vals = lo + u * (hi - lo)
    return [float(x) for x in vals]


def load_spec(path: str | Path) -> StudySpec:
    """Read and validate a study file; raises ParameterError naming the key and the allowed values."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ParameterError("SPEC", str(path), "an existing study file (TOML)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("SPEC", str(path), "valid TOML", str(exc)) from None
    return parse_spec(doc, default_name=path.stem)


def parse_spec(doc: dict[str, Any], *, default_name: str = "study") -> StudySpec:
    """Validate a parsed study document (see the module docstring)."""
    st = doc.get("study")
    if not isinstance(st, dict):
        raise ParameterError("[study]", st, "a table with leg, duration, seeds, pilot, preset")
    unknown = set(st) - set(_STUDY_DEFAULTS) - {"name"}
    if unknown:
        raise ParameterError(f"[study].{sorted(unknown)[0]}", st[sorted(unknown)[0]], "one of " + ", ".join(["name", *_STUDY_DEFAULTS]))
    study = {**_STUDY_DEFAULTS, **{k: v for k, v in st.items() if k != "name"}}
    study["seeds"] = list(study["seeds"]) if isinstance(study["seeds"], list) else study["seeds"]
    _check_study(study)
    grid = doc.get("grid", {})
    rand = doc.get("random", {})
    if not isinstance(grid, dict) or not isinstance(rand, dict):
        raise ParameterError("[grid]/[random]", type(grid).__name__, "tables")
    for k, v in grid.items():
        _check_key(f"[grid].{k!r}", k)
        if not isinstance(v, list) or not v:
            raise ParameterError(f"[grid].{k!r}", v, "a non-empty list of values")
        if k in _CHOICES:
            for x in v:
                _check_choice(f"[grid].{k!r}", k, x)
        if k == "model_error":
            for x in v:
                _check_model_error(f"[grid].{k!r}", x)
    for k, r in rand.items():
        where = f"[random].{k!r}"
        _check_key(where, k)
        if k in POINT_KEYS and k != "model_error":
            raise ParameterError(where, r, "a numeric key (model_error or SECTION.FIELD)")
        if k in grid:
            raise ParameterError(where, r, "a key not also in [grid]")
        if not isinstance(r, dict) or not {"low", "high", "n"} <= set(r) or set(r) - {"low", "high", "n", "log"}:
            raise ParameterError(where, r, "{low = .., high = .., n = .., log = true|false}")
        lo, hi, n = r["low"], r["high"], r["n"]
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in (lo, hi)) or not lo < hi:
            raise ParameterError(f"{where}.low/high", (lo, hi), "finite numbers with low < high")
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= 100000:
            raise ParameterError(f"{where}.n", n, "an integer in [1, 100000]")
        if r.get("log", False) and lo <= 0:
            raise ParameterError(f"{where}.low", lo, "> 0 with log = true")
        if k == "model_error":
            _check_model_error(where, lo)
            _check_model_error(where, hi)
    name = st.get("name", default_name)
    tables = {k: v for k, v in doc.items() if k not in ("study", "grid", "random")}
    for k in tables:
        if k not in ("tune", "report"):
            raise ParameterError(f"[{k}]", "table", "one of [study], [grid], [random], [tune], [report]")
    return StudySpec(name=str(name), study=study, grid={k: list(v) for k, v in grid.items()}, random=dict(rand), tables=tables)


def _check_key(where: str, key: str) -> None:
    if key in POINT_KEYS:
        return
    try:
        check_set_key(key)
    except ParameterError as exc:
        raise ParameterError(where, key, exc.allowed) from None


def _check_choice(where: str, key: str, x: Any) -> None:
    if x not in _CHOICES[key]:
        raise ParameterError(where, x, "one of " + ", ".join(repr(c) for c in _CHOICES[key]))


def _check_model_error(where: str, x: Any) -> None:
    if not isinstance(x, (int, float)) or isinstance(x, bool) or not 0.0 <= x < 1.0:
        raise ParameterError(where, x, "a number in [0, 1)")


def _check_study(s: dict[str, Any]) -> None:
    for k in ("leg", "controller", "predictor", "accel"):
        _check_choice(f"[study].{k}", k, s[k])
    d = s["duration"]
    if not isinstance(d, (int, float)) or isinstance(d, bool) or not 0.0 < d <= 3600.0:
        raise ParameterError("[study].duration", d, "a number of seconds in (0, 3600]")
    r = s["rate"]
    if not isinstance(r, (int, float)) or isinstance(r, bool) or not 200.0 <= r <= 2000.0:
        raise ParameterError("[study].rate", r, "a number in [200, 2000] Hz")
    seeds = s["seeds"]
    if not isinstance(seeds, list) or not seeds or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**31 for x in seeds):
        raise ParameterError("[study].seeds", seeds, "a non-empty list of integers in [0, 2^31)")
    if len(set(seeds)) != len(seeds):
        raise ParameterError("[study].seeds", seeds, "distinct integers")
    _check_model_error("[study].model_error", s["model_error"])
    sp = s["speed"]
    if not isinstance(sp, (int, float)) or isinstance(sp, bool) or not 0.0 < sp <= 3.0:
        raise ParameterError("[study].speed", sp, "a walking speed in (0, 3] m/s")
    if not isinstance(s["pilot"], str) or not isinstance(s["preset"], str):
        raise ParameterError("[study].pilot/preset", (s["pilot"], s["preset"]), "names (strings)")
    if not isinstance(s["set"], list) or not all(isinstance(x, str) and "=" in x for x in s["set"]):
        raise ParameterError("[study].set", s["set"], 'a list of "SECTION.FIELD=VALUE" strings')
    for item in s["set"]:
        _check_key("[study].set", item.partition("=")[0].strip())
    if not isinstance(s["sample_seed"], int) or isinstance(s["sample_seed"], bool) or s["sample_seed"] < 0:
        raise ParameterError("[study].sample_seed", s["sample_seed"], "an integer >= 0")

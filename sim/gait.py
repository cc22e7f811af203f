"""Normal-walking hip and knee trajectories from published data, walking speed -> cadence, and a gait pilot.

Data: Schwartz, Rozumalski & Trost (2008), "The effect of walking speed on the
gait of typically developing children", J. Biomech. 41(8):1639-1650: mean and
SD of sagittal hip and knee angles every 2 % of the gait cycle for five speed
groups, with each group's dimensionless speed, cadence and step length
(``backend/assets/gait/``, provenance in ``backend/assets/gait/README.md``).

Dimensionless quantities (Hof 1996, as used by Schwartz et al.):
    speed_hat = v / sqrt(g L),   cadence_hat = f_step / sqrt(g / L),
with L the leg length and f_step the step frequency (steps/s; a gait cycle is
two steps).  The published group means satisfy speed_hat = step_length_hat x
cadence_hat to within 0.005, which checks the units.

Speed -> cadence: the power law cadence_hat = a speed_hat^b fitted (log-log
least squares) to the five group means: b ~ 0.58, the classic "cadence grows
like the square root of speed" form (Grieve & Gear 1966).  Speed -> pattern:
the group mean curves interpolated linearly in speed_hat, clamped to the
slowest / fastest group outside their range.

Angles: hip flexion (thigh relative to the pelvis, positive forward) and knee
flexion (positive folded), both in rad here; the pilot's pelvis is the fixed
top of the two-link leg, upright (the data's ~12 deg anterior pelvic tilt is not
modelled).
"""

from __future__ import annotations

import bisect
import csv
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from backend.assets import asset_path
from backend.params import ParameterError, Validated, param

__all__ = [
    "GAIT_DIR",
    "GROUPS",
    "GaitData",
    "load_gait_data",
    "cadence_for_speed",
    "stride_period",
    "GaitParams",
    "GaitPilot",
    "SPEED_RANGE",
]

GAIT_DIR = asset_path("gait")
GROUPS = ("very_slow", "slow", "free", "fast", "very_fast")
SPEED_RANGE = (0.2, 2.0)
"""Walking speeds (m/s) a GaitPilot accepts."""
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class GaitData:
    """The published tables, in SI (rad), on the data's own grid."""

    percent: np.ndarray
    """(51,) % of the gait cycle, 0..100 step 2 (0 = heel strike)."""
    hip: np.ndarray
    """(5, 51) mean hip flexion per speed group (rad)."""
    knee: np.ndarray
    """(5, 51) mean knee flexion per speed group (rad)."""
    hip_sd: np.ndarray
    knee_sd: np.ndarray
    speed_hat: np.ndarray
    """(5,) mean dimensionless speed per group."""
    cadence_hat: np.ndarray
    """(5,) mean dimensionless cadence (steps) per group."""
    step_length_hat: np.ndarray
    foot_off_percent: np.ndarray
    """(5,) published ipsilateral foot-off (% cycle) per group."""
    n_subjects: np.ndarray

    def power_law(self) -> tuple[float, float]:
        """(a, b) of cadence_hat = a speed_hat^b, log-log least squares over the groups."""
        b, log_a = np.polyfit(np.log(self.speed_hat), np.log(self.cadence_hat), 1)
        return float(math.exp(log_a)), float(b)


@lru_cache(maxsize=4)
def load_gait_data(folder: str | None = None) -> GaitData:
    """Read ``schwartz2008_hip_knee_deg.csv`` and ``schwartz2008_speed_cadence.csv``."""
    d = Path(folder) if folder else GAIT_DIR
    with open(d / "schwartz2008_hip_knee_deg.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    pct = np.array([float(r["percent_gait_cycle"]) for r in rows])

    def col(joint: str, stat: str) -> np.ndarray:
        return np.radians(np.array([[float(r[f"{joint}_{g}_{stat}"]) for r in rows] for g in GROUPS]))

    with open(d / "schwartz2008_speed_cadence.csv", newline="") as f:
        srows = {r["group"]: r for r in csv.DictReader(f)}
    get = lambda k: np.array([float(srows[g][k]) for g in GROUPS])  # noqa: E731
    return GaitData(
        percent=pct,
        hip=col("hip", "mean"),
        knee=col("knee", "mean"),
        hip_sd=col("hip", "sd"),
        knee_sd=col("knee", "sd"),
        speed_hat=get("speed_hat_mean"),
        cadence_hat=get("cadence_hat_mean"),
        step_length_hat=get("step_length_hat_mean"),
        foot_off_percent=get("foot_off_percent"),
        n_subjects=get("n"),
    )


def _check_speed(v: float) -> float:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and SPEED_RANGE[0] <= v <= SPEED_RANGE[1]):
        raise ParameterError("speed", v, f"in [{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}] m/s")
    return float(v)


def cadence_for_speed(v: float, leg_length: float = 0.854, g: float = 9.81, data: GaitData | None = None) -> float:
    """Cadence (steps/min) at walking speed ``v`` (m/s) for a leg of ``leg_length`` (m).

    cadence_hat = a speed_hat^b (fitted to the published group means), then
    f_step = cadence_hat sqrt(g / L).
    """
    v = _check_speed(v)
    data = data or load_gait_data()
    a, b = data.power_law()
    v_hat = v / math.sqrt(g * leg_length)
    return 60.0 * a * v_hat**b * math.sqrt(g / leg_length)


def stride_period(v: float, leg_length: float = 0.854, g: float = 9.81, data: GaitData | None = None) -> float:
    """Gait-cycle (stride, two steps) period (s) at walking speed ``v``."""
    return 120.0 / cadence_for_speed(v, leg_length, g, data)


def pattern_for_speed(v: float, leg_length: float = 0.854, g: float = 9.81, data: GaitData | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(hip, knee) mean curves (rad) at speed ``v`` on the data's 0..98 % grid (50 samples, periodic)."""
    data = data or load_gait_data()
    v_hat = _check_speed(v) / math.sqrt(g * leg_length)
    s = data.speed_hat
    if v_hat <= s[0]:
        i, w = 0, 0.0
    elif v_hat >= s[-1]:
        i, w = len(s) - 2, 1.0
    else:
        i = int(np.searchsorted(s, v_hat) - 1)
        w = (v_hat - s[i]) / (s[i + 1] - s[i])
    hip = (1 - w) * data.hip[i] + w * data.hip[i + 1]
    knee = (1 - w) * data.knee[i] + w * data.knee[i + 1]
    return hip[:-1], knee[:-1]  # 100 % repeats 0 % (to within 0.6 deg)


@dataclass(frozen=True)
class GaitParams(Validated):
    """How the gait pilot is built from the data."""

    speed: float = param(1.0, lo=SPEED_RANGE[0], hi=SPEED_RANGE[1], unit="m/s", doc="walking speed", live=True)
    leg_length: float = param(0.854, lo=0.3, hi=1.5, unit="m", doc="pilot leg length L for the dimensionless speed (0.491 H for H = 1.74 m)")
    thigh: float = param(0.4263, lo=0.1, hi=1.0, unit="m", doc="pilot thigh length (foot-contact kinematics)")
    shank: float = param(0.4280, lo=0.1, hi=1.0, unit="m", doc="pilot shank length (foot-contact kinematics)")
    n_harmonics: int = param(12, lo=1, hi=24, doc="Fourier harmonics kept from the 50-sample curves")
    table_size: int = param(2048, lo=128, hi=1 << 16, doc="phase samples of the tabulated pattern")
    speed_ramp: float = param(1.0, lo=0.0, hi=10.0, unit="s", doc="a speed change is blended in over this time")
    g: float = param(9.81, lo=0.0, hi=20.0, lo_open=True, unit="m/s²", doc="gravity (dimensionless speed)")


class _Table:
    """One speed's pattern: hip/knee position and d/dphi on a phase grid (rad, rad/rad)."""

    def __init__(self, hip: np.ndarray, knee: np.ndarray, n_h: int, size: int, phase0: float) -> None:
        M = hip.size
        grid = np.arange(size + 1) * (TWO_PI / size) + phase0
        k = np.arange(n_h + 1)

        def series(y: np.ndarray):
            spec = np.fft.rfft(y)[: n_h + 1] / M
            spec[1:] *= 2.0
            ang = np.outer(grid, k)
            pos = (np.cos(ang) @ spec.real) - (np.sin(ang) @ spec.imag)
            vel = -(np.sin(ang) @ (spec.real * k)) - (np.cos(ang) @ (spec.imag * k))
            return pos.tolist(), vel.tolist()

        self.hip, self.dhip = series(hip)
        self.knee, self.dknee = series(knee)
        self.scale = size / TWO_PI
        self.size = size

    def at(self, phi: float) -> tuple[float, float, float, float]:
        """(hip, knee, d hip/d phi, d knee/d phi) at phase phi (any real).

        Cubic Hermite between table points from the tabulated values and
        slopes, so the returned slope is exactly the derivative of the returned
        position (the pilot's velocity is consistent with its angle).
        """
        x = (phi % TWO_PI) * self.scale
        i = int(x)
        if i >= self.size:
            i = self.size - 1
        s = x - i
        d = 1.0 / self.scale  # phase step
        s2 = s * s
        s3 = s2 * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
        g00, g10, g01, g11 = (6 * s2 - 6 * s) / d, 3 * s2 - 4 * s + 1, (6 * s - 6 * s2) / d, 3 * s2 - 2 * s
        out = []
        for y, m in ((self.hip, self.dhip), (self.knee, self.dknee)):
            y0, y1, m0, m1 = y[i], y[i + 1], m[i], m[i + 1]
            out.append((h00 * y0 + h10 * d * m0 + h01 * y1 + h11 * d * m1, g00 * y0 + g10 * m0 + g01 * y1 + g11 * m1))
        (h, dh), (k, dk) = out
        return h, k, dh, dk


@dataclass
class _Segment:
    t0: float
    ramp: float
    phi0: float
    w0: float
    w1: float
    tab0: _Table
    tab1: _Table
    speed: float


class GaitPilot:
    """The pilot's hip and knee following the published normal-walking pattern at a walking speed.

    ``pilot(t) -> (x_h, dx_h)`` in joint coordinates (hip, knee flexion; rad,
    rad/s), arrays of shape (2,); :meth:`sample` returns the same four floats
    for the simulator's inner loop.  ``phase(t)`` is unwrapped; phase 0 is the
    pilot's heel strike as the simulated foot contact detects it (see
    :meth:`contact`), which is at ``heel_strike_percent`` of the data's cycle.

    Foot contact (the smart shoes' plantar sensor): the foot is on the ground
    while the ankle moves backwards relative to the hip, i.e. while it stays
    put in the world as the body passes over it.  From the data this gives
    foot-off at 66/61/60/59 % for the very slow/slow/free/fast groups
    (published: 68/62/59/58 %) and heel strike at ~97 % (end of terminal-swing
    retraction; the data's 0 % is the marker-based initial contact).

    ``set_speed(v, t)`` changes the walking speed from time ``t`` on: cadence
    and pattern are blended over ``speed_ramp`` seconds, phase-continuously.
    """

    name = "gait"

    def __init__(self, params: GaitParams | None = None, *, data: GaitData | None = None) -> None:
        self.params = params if params is not None else GaitParams()
        self.data = data or load_gait_data()
        p = self.params
        hip, knee = pattern_for_speed(p.speed, p.leg_length, p.g, self.data)
        probe = _Table(hip, knee, p.n_harmonics, p.table_size, 0.0)
        self.heel_strike_phase = self._heel_strike(probe)
        self.heel_strike_percent = 100.0 * self.heel_strike_phase / TWO_PI
        self._tables: dict[float, _Table] = {}
        tab = self._table(p.speed)
        w = TWO_PI / stride_period(p.speed, p.leg_length, p.g, self.data)
        self._segs: list[_Segment] = [_Segment(0.0, 0.0, 0.0, w, w, tab, tab, p.speed)]
        self._starts = [0.0]
        self._memo: dict[float, tuple[float, tuple]] = {}

    # -- construction ------------------------------------------------------------
    def _table(self, v: float) -> _Table:
        tab = self._tables.get(v)
        if tab is None:
            p = self.params
            hip, knee = pattern_for_speed(v, p.leg_length, p.g, self.data)
            tab = _Table(hip, knee, p.n_harmonics, p.table_size, self.heel_strike_phase)
            self._tables[v] = tab
        return tab

    def _heel_strike(self, tab: _Table) -> float:
        """Phase (data frame) where the ankle's backward motion starts: swing -> stance."""
        n = tab.size
        phis = np.arange(n) * (TWO_PI / n)
        back = np.array([self._ankle_dx(*tab.at(ph)) < 0.0 for ph in phis])
        starts = np.flatnonzero(back & ~np.roll(back, 1))
        if starts.size == 0:
            return 0.0
        return float(phis[starts[-1]])

    def _ankle_dx(self, h: float, k: float, dh: float, dk: float) -> float:
        """d/dt of the ankle's forward position relative to the hip, per unit phase rate."""
        p = self.params
        return p.thigh * math.cos(h) * dh + p.shank * math.cos(h - k) * (dh - dk)

    # -- speed ---------------------------------------------------------------------
    @property
    def speed(self) -> float:
        return self._segs[-1].speed

    def set_speed(self, v: float, t: float) -> None:
        """Walk at ``v`` (m/s) from time ``t`` on (blended over ``params.speed_ramp``)."""
        v = _check_speed(v)
        last = self._segs[-1]
        if t < last.t0 + last.ramp:
            t = last.t0 + last.ramp  # one ramp at a time
        p = self.params
        w1 = TWO_PI / stride_period(v, p.leg_length, p.g, self.data)
        phi0 = self._phase_in(last, t)
        seg = _Segment(t, p.speed_ramp, phi0, last.w1, w1, last.tab1, self._table(v), v)
        self._segs.append(seg)
        self._starts.append(t)
        self._memo.clear()

    def _seg(self, t: float) -> _Segment:
        return self._segs[bisect.bisect_right(self._starts, t) - 1] if t >= 0.0 else self._segs[0]

    @staticmethod
    def _phase_in(s: _Segment, t: float) -> float:
        dt = t - s.t0
        if s.ramp > 0.0 and dt < s.ramp:
            return s.phi0 + s.w0 * dt + 0.5 * (s.w1 - s.w0) * dt * dt / s.ramp
        r = s.ramp
        return s.phi0 + 0.5 * (s.w0 + s.w1) * r + s.w1 * (dt - r)

    # -- trajectory ------------------------------------------------------------------
    def sample(self, t: float, shift: float = 0.0) -> tuple[float, float, float, float]:
        """(hip, knee, d hip/dt, d knee/dt) at time t (rad, rad/s); ``shift``: a phase offset (rad, the other leg's pi).

        The newest answer per ``shift`` is kept: the plant asks for the same time
        up to three times a tick (an RK4 stage, the sensors, the foot contact).
        """
        hit = self._memo.get(shift)
        if hit is not None and hit[0] == t:
            return hit[1]
        out = self._sample(t, shift)
        self._memo[shift] = (t, out)
        return out

    def _sample(self, t: float, shift: float) -> tuple[float, float, float, float]:
        s = self._seg(t)
        dt = t - s.t0
        phi = self._phase_in(s, t) + shift
        if s.ramp > 0.0 and 0.0 <= dt < s.ramp:
            u = dt / s.ramp
            w = s.w0 + (s.w1 - s.w0) * u
            h0, k0, dh0, dk0 = s.tab0.at(phi)
            h1, k1, dh1, dk1 = s.tab1.at(phi)
            du = 1.0 / s.ramp
            return (
                h0 + u * (h1 - h0),
                k0 + u * (k1 - k0),
                w * (dh0 + u * (dh1 - dh0)) + du * (h1 - h0),
                w * (dk0 + u * (dk1 - dk0)) + du * (k1 - k0),
            )
        h, k, dh, dk = s.tab1.at(phi)
        return h, k, s.w1 * dh, s.w1 * dk

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        h, k, dh, dk = self.sample(t)
        return np.array([h, k]), np.array([dh, dk])

    def phase(self, t: float) -> float:
        """Unwrapped gait phase (rad); multiples of 2 pi at the pilot's heel strikes."""
        return self._phase_in(self._seg(t), t)

    def percent(self, t: float) -> float:
        """% of the data's gait cycle (0 = the data's initial contact) at time t."""
        return (100.0 * (self.phase(t) + self.heel_strike_phase) / TWO_PI) % 100.0

    def period(self, t: float = 0.0) -> float:
        """Stride period (s) at time t."""
        s = self._seg(t)
        dt = t - s.t0
        w = s.w1 if (s.ramp <= 0.0 or dt >= s.ramp) else s.w0 + (s.w1 - s.w0) * dt / s.ramp
        return TWO_PI / w

    def contact(self, t: float) -> bool:
        """Simulated foot contact: the ankle moves backwards relative to the hip."""
        h, k, dh, dk = self.sample(t)
        return self._ankle_dx(h, k, dh, dk) < 0.0

    def ankle(self, t: float) -> tuple[float, float]:
        """Ankle position relative to the hip (m): (forward, up)."""
        h, k, _, _ = self.sample(t)
        p = self.params
        return p.thigh * math.sin(h) + p.shank * math.sin(h - k), -(p.thigh * math.cos(h) + p.shank * math.cos(h - k))

    def duration(self, n_cycles: int) -> float:
        """Time of the first ``n_cycles`` gait cycles at the starting speed."""
        return n_cycles * TWO_PI / self._segs[0].w1

    def describe(self) -> dict:
        p = self.params
        a, b = self.data.power_law()
        return {
            "kind": self.name,
            **p.to_dict(),
            "data": "Schwartz, Rozumalski & Trost 2008, J. Biomech. 41(8):1639-1650 (backend/assets/gait)",
            "cadence_law": {"a": a, "b": b, "form": "cadence_hat = a * speed_hat**b"},
            "cadence_steps_per_min": cadence_for_speed(p.speed, p.leg_length, p.g, self.data),
            "stride_period_s": stride_period(p.speed, p.leg_length, p.g, self.data),
            "heel_strike_percent": self.heel_strike_percent,
            "speed_changes": [[s.t0, s.speed] for s in self._segs[1:]],
        }

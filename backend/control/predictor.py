"""The interaction predictor (Sec. 2.1): an oscillator, a rhythmic DMP and what it learns from.

Two learning modes, one per-tick path:

``paper``
    Eq. 3 as printed (features [z, sqrt(E0)]) learning, once per gait cycle,
    the exoskeleton's recorded angle theta_d = theta (eq. 5, Alg. 1).  It replays
    the exoskeleton's own lagging motion, so its torque tends to zero and MIP
    tends to SAC (docs/PAPER.md).

``ilc`` (default)
    Anticipates, in the spirit of iterative learning control.  From each gait
    cycle n it learns the target

        theta_target,n+1(phi) = theta_eff,n(phi) + L e_n(phi),

    where e_n = theta_h - theta is recovered from the measured interaction
    torque through the coupling impedance, k_b e' + k_c e = tau_h (eq. 13),
    harmonic by harmonic; theta_eff = theta + a (theta_hat - theta) is the
    prediction actually applied (a = authority), and the target is low-passed
    to ``n_harmonics``.  With L ~ 2 the error contracts by
    |1 - L K / (Z + 2K)| per cycle (docs/PAPER.md): nearly dead-beat.  A gate on
    the predictor's authority drops it to zero at once when the pilot leaves
    the pattern learned in the last cycle (by more than the tolerance tied to
    the change seen from one cycle to the next) and recovers it over
    ``gate_recover`` seconds, so at a gait-pattern switch the pilot never
    fights a stiff prediction of the old pattern.

Threading: one control thread calls :meth:`DmpPredictor.step`; learning runs
inside the step at a gait event (lockstep) or, with ``learn_async``, in a
worker that hands the new weights back at a later tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..gains import Gains
from ..params import ParameterError
from ..types import PlantState, Prediction
from .dmp import TWO_PI, DmpParams, Oscillator, RhythmicDmp
from .predictor_params import PREDICTOR_MODES, PredictorParams

__all__ = ["PredictorParams", "DmpPredictor", "make_predictor", "predictor_for", "PREDICTOR_MODES"]

class DmpPredictor:
    """Oscillator + DMP + per-cycle learning.  See the module docstring.

    Args:
        params: predictor configuration.
        dmp: DMP structure; ``features`` defaults to [z, sqrt(E0)] in ``paper`` mode.
        dt: control period (s), sizes the cycle buffer.
        learn_async: optional ``submit(fn) -> handle`` with ``handle.done()`` and
            ``handle.result()`` (e.g. a ThreadPoolExecutor's submit) to run the
            per-cycle learning off the control thread.
    """

    def __init__(
        self,
        params: PredictorParams | None = None,
        dmp: DmpParams | None = None,
        *,
        dt: float = 1e-3,
        learn_async: Callable | None = None,
    ) -> None:
        self.params = params if params is not None else PredictorParams()
        if dmp is None:
            dmp = DmpParams(features="paper" if self.params.mode == "paper" else "zu")
        self.dmp_params = dmp
        self.dt = dt
        self.learn_async = learn_async
        self._cap = int(math.ceil(self.params.max_period / dt)) + 2
        self._buf: list[tuple] = []  # per tick: t, theta, dtheta, tau_h, theta_h, theta_hat, authority
        self.cycles_learned = 0
        self.learn_seconds: list[float] = []
        self._nominal: tuple[np.ndarray, float] | None = None
        self.reset()

    def pretrain(self, pattern, period: float) -> None:
        """Make ``pattern`` the nominal cycle the DMP is trained on before a trial (and after each reset).

        Args:
            pattern: one gait cycle of the pilot's angle (rad), sampled uniformly in
                phase from heel strike; any length >= 8 (resampled spectrally).
            period: its period (s); the oscillator starts with it.
        """
        src = np.asarray(pattern, dtype=float)
        if src.ndim != 1 or src.size < 8 or not np.all(np.isfinite(src)):
            raise ParameterError("pretrain.pattern", getattr(src, "shape", src), "a finite 1-D array of >= 8 samples (rad)")
        if not (self.params.min_period <= period <= self.params.max_period):
            raise ParameterError("pretrain.period", period, f"in [{self.params.min_period:g}, {self.params.max_period:g}] s")
        M = self.params.grid
        spec = np.fft.rfft(src) * (M / src.size)
        full = np.zeros(M // 2 + 1, dtype=complex)
        k = min(full.size, spec.size)
        full[:k] = spec[:k]
        self._nominal = (_lowpass(np.fft.irfft(full, M), self.params.n_harmonics), float(period))
        self.reset()

    # -- setup -------------------------------------------------------------
    def reset(self) -> None:
        p = self.params
        self._phase_grid = np.arange(p.grid) * (TWO_PI / p.grid)
        if self._nominal is None:
            self._nominal = (p.nominal_amplitude * np.sin(self._phase_grid), p.nominal_period)
        pattern, period = self._nominal
        self.osc = Oscillator(self.dmp_params, period)
        self.dmp = RhythmicDmp(self.dmp_params)
        if p.pretrain_passes:
            self.dmp.fit_cycle(pattern, period=period, passes=p.pretrain_passes, n_harmonics=p.n_harmonics)
        self._target = pattern  # what the DMP was last taught (phase grid)
        vel = _spectral_derivative(pattern, TWO_PI / period)
        self._set_pattern(pattern, vel, change=0.0, resid=(0.0, 0.0))
        self._buf = []
        self._t_event = None
        self._authority = 1.0
        self._e_hat = 0.0
        self._e_hat_ok = False
        self._decay_key: tuple | None = None
        self._decay = 0.0
        self._swing_w = 1.0
        self._pending = None
        self._started = False
        self.cycles_learned = 0
        self.skipped_cycles = 0
        self.gate_events = 0
        self._hold = False

    def _set_pattern(self, pos, vel, *, change: float, resid: tuple[float, float]) -> None:
        """The pilot pattern expected in the coming cycle, and the planned lead of the
        prediction over it (target - pattern), on the phase grid: what the gate checks."""
        p = self.params
        wrap = lambda y: np.concatenate([y, y[:2]]).tolist()  # noqa: E731  index i + 1 always exists
        self._pat_pos = wrap(pos)
        self._pat_vel = wrap(vel)
        self._pat_scale = p.grid / TWO_PI
        vel_scale = TWO_PI / max(self.osc.period, 1e-3)
        lead = self._target - pos
        self._pat_lead = wrap(lead)
        self._pat_dlead = wrap(_spectral_derivative(lead, vel_scale))
        self._tol_pos = min(p.gate_pos_max, p.gate_pos_floor + p.gate_noise_k * resid[0] + p.gate_change_k * change)
        self._tol_vel = min(p.gate_vel_max, p.gate_vel_floor + p.gate_noise_k * resid[1] + p.gate_change_k * change * vel_scale)
        # the DMP reproduces its target only to its fit error: the prediction check is looser
        self._tol_pred = p.gate_pred_k * self._tol_pos
        self._tol_dpred = p.gate_pred_vel + p.gate_pred_k * self._tol_vel

    # -- per tick ------------------------------------------------------------
    def step(self, state: PlantState, dt: float, gains: Gains) -> Prediction:
        phi, th, dth, authority = self._tick(
            state.t, state.theta, state.dtheta, state.theta_h, state.dtheta_h, state.tau_h, state.gait_event, state.stance, dt, gains
        )
        return Prediction(phi=phi, omega=self.osc.omega, theta_hat=th, dtheta_hat=dth, authority=authority)

    def _tick(self, t, theta, dtheta, theta_h, dtheta_h, tau_h, event, stance, dt, gains, lead=None):
        """One tick on scalars: (phi, theta_hat, dtheta_hat, authority).

        ``lead``: ``(phi, oscillator)`` of the leader that advanced the shared
        phase this tick already (a follower of :class:`~backend.control.joints.JointPredictor`,
        whose own ``osc`` is a read-only view of that oscillator): the phase is
        read, never advanced (the same numbers as through the view, without its hops).
        """
        dmp = self.dmp
        if self._pending is not None and self._pending.done():
            self._apply(self._pending.result())
            self._pending = None
        if event:
            self._on_gait_event(t, gains)
        osc = self.osc if lead is None else lead[1]
        first = not self._started
        if first:  # first tick: start on the pilot's heel strike, on the learned cycle
            self._started = True
            dmp.reset(self._target[0])
        if first or event:  # heel strike: the pilot is at phase 0 now
            if lead is None:
                osc.reset_phase(0.0)
            phi = 0.0
        else:
            phi = osc.step(dt) if lead is None else lead[0]
        th, dth = dmp.step(phi, osc.z, osc.ku, 1e-9 if first else dt, osc.tau)
        p = self.params
        authority = self._gate_at(theta, dtheta, theta_h, dtheta_h, tau_h, phi, dt) if p.mode == "ilc" else 1.0
        if p.swing_only:
            # the paper's MIP acts in swing: fade out in stance, back in at toe-off (never a step)
            rate = dt / p.gate_recover if p.gate_recover > 0 else 1.0
            w = self._swing_w
            w = max(0.0, w - rate) if stance else min(1.0, w + rate)
            self._swing_w = w
            authority = min(authority, w)  # recorded as applied, so learning stays consistent
        buf = self._buf
        if len(buf) < self._cap:  # an over-long cycle is not learned from (see _on_gait_event)
            buf.append((t, theta, dtheta, tau_h, theta_h, th, authority))
        return phi, th, dth, authority

    def _gate_at(self, theta, dtheta, theta_h, dtheta_h, tau_h, phi: float, dt: float) -> float:
        p = self.params
        # the pilot now: theta + e, e from k_b e' + k_c e = tau_h (exact for tau_h held over dt)
        if p.error_source == "angle":
            pos, vel = theta_h, dtheta_h
            ok = not (math.isnan(pos) or math.isnan(vel))
        else:
            ok = not math.isnan(tau_h)
            if ok:
                kc, kb = p.k_c_hat, p.k_b_hat
                if not self._e_hat_ok:
                    self._e_hat, self._e_hat_ok = tau_h / kc, True
                if self._decay_key != (dt, p):  # exp(-kc/kb dt): once per period and parameter set
                    self._decay_key, self._decay = (dt, p), math.exp(-kc / kb * dt) if kb > 0 else 0.0
                decay = self._decay
                e_hat = self._e_hat = self._e_hat * decay + (1.0 - decay) * tau_h / kc
                de = (tau_h - kc * e_hat) / kb if kb > 0 else 0.0
                pos, vel = theta + e_hat, dtheta + de
        if not ok or not p.gate:
            return self._authority if not p.gate else 0.0
        if self._hold:
            return 0.0
        x = phi * self._pat_scale
        i = int(x)
        fr = x - i
        pp, pv = self._pat_pos, self._pat_vel
        pl, pdl = self._pat_lead, self._pat_dlead
        # has the pilot left the pattern it walked last cycle ...
        d_pos = abs(pos - (pp[i] + fr * (pp[i + 1] - pp[i])))
        d_vel = abs(vel - (pv[i] + fr * (pv[i + 1] - pv[i])))
        # ... or is the prediction not leading the pilot by what was planned?
        d_pred = abs(self.dmp.theta_hat - pos - (pl[i] + fr * (pl[i + 1] - pl[i])))
        d_dpred = abs(self.dmp.dtheta_hat - vel - (pdl[i] + fr * (pdl[i + 1] - pdl[i])))
        if d_pos > self._tol_pos or d_vel > self._tol_vel or d_pred > self._tol_pred or d_dpred > self._tol_dpred:
            if self._authority > 0.0:
                self.gate_events += 1
            self._authority = 0.0
        elif self._authority < 1.0:
            rec = p.gate_recover
            self._authority = 1.0 if rec <= 0 else min(1.0, self._authority + dt / rec)
        return self._authority

    # -- per gait cycle --------------------------------------------------------
    def _on_gait_event(self, t: float, gains: Gains) -> None:
        p = self.params
        t_prev, self._t_event = self._t_event, t
        buf, self._buf = self._buf, []
        n = len(buf)
        if t_prev is None:
            return
        period = t - t_prev
        if not (p.min_period <= period <= p.max_period) or n < 8 or n >= self._cap:
            return  # not a believable gait cycle: keep the old model
        prev_period = self.osc.period
        self.osc.set_period(period)
        data = np.array(buf, dtype=float).T
        if (
            p.mode == "ilc"
            and float(np.mean(data[6])) < 0.5
            and abs(period - prev_period) > p.switch_period_change * prev_period
        ):
            # A pattern switch inside this cycle (gated, and its period changed): the
            # time-fraction phase of a cycle whose frequency changed midway distorts the
            # pattern, so learn from the next, clean cycle instead (gated until then).
            self.skipped_cycles += 1
            self._hold = True  # the model is known stale: SAC until the next cycle is learned
            self._authority = 0.0
            return
        job = _LearnJob(self, data, t_prev, period, gains.learn_gain, gains.lam)
        if self.learn_async is None:
            self._apply(job(), at_event=True)
        else:
            if self._pending is not None:  # the last one never came back: drop it
                self._pending = None
            self._pending = self.learn_async(job)

    def _apply(self, result: "_LearnResult", at_event: bool = False) -> None:
        # blend small (learning) changes in; after a gated cycle the predictor has no
        # authority anyway, and a slow blend from a stale pattern would pull the pilot
        changeover = 0 if result.gated else int(self.params.changeover * self.osc.period / self.dt)
        self.dmp.set_weights(result.weights, changeover=changeover, tables=result.tables)
        if result.gated:
            # start the transformation system on the new cycle (no authority: no torque step)
            # at an event this tick integrates eq. 2 up to phase 0: start from the previous tick's phase
            phi = -self.osc.omega * self.dt if at_event else self.osc.phi
            target = _lowpass(result.target, self.params.n_harmonics)
            self.dmp.reset(float(np.interp(phi % TWO_PI, self._phase_grid, target, period=TWO_PI)))
        self._target = result.target
        self._set_pattern(result.pattern_pos, result.pattern_vel, change=result.change, resid=result.resid)
        self.cycles_learned += 1
        self.learn_seconds.append(result.seconds)
        self._hold = False


@dataclass
class _LearnResult:
    weights: np.ndarray
    target: np.ndarray
    pattern_pos: np.ndarray
    pattern_vel: np.ndarray
    change: float
    resid: tuple[float, float]
    seconds: float
    gated: bool
    tables: tuple[list, list]


class _LearnJob:
    """One gait cycle's learning, on copies only (safe to run in another thread)."""

    def __init__(self, pred: DmpPredictor, data: np.ndarray, t0: float, period: float, L: float, lam: float) -> None:
        self.p = pred.params
        self.dmp = RhythmicDmp.__new__(RhythmicDmp)
        self.dmp.__dict__.update(pred.dmp.__dict__)
        self.dmp.w = pred.dmp.w.copy()
        self.data, self.t0, self.period, self.L, self.lam = data, t0, period, L, lam
        self.grid = pred._phase_grid
        self.prev_pattern = np.asarray(pred._pat_pos[:-2])
        self.prev_target = pred._target

    def __call__(self) -> _LearnResult:
        import time

        t_start = time.perf_counter()
        p = self.p
        t, theta, dtheta, tau_h, theta_h, th_hat, auth = self.data
        M = p.grid
        omega = TWO_PI / self.period
        # the pilot's phase within the cycle is its time fraction (plantar events bound the cycle)
        ph = (t - self.t0) * omega
        on_grid = lambda y: np.interp(self.grid, ph, y, period=TWO_PI)  # noqa: E731
        theta_g = on_grid(theta)
        harm = np.arange(M // 2 + 1)
        if p.error_source == "angle" or np.any(np.isnan(tau_h)):
            e_g = on_grid(theta_h) - theta_g
        else:
            # k_b e' + k_c e = tau_h, harmonic by harmonic (eq. 13 inverted; exact for a periodic cycle)
            spec = np.fft.rfft(on_grid(tau_h)) / (p.k_c_hat + 1j * harm * omega * p.k_b_hat)
            e_g = np.fft.irfft(spec, M)
        pattern = theta_g + e_g  # the pilot's own cycle, as seen from the exoskeleton
        if p.mode == "paper":
            target = theta_g  # eq. 5 with theta_d = the exoskeleton's recorded angle
        else:
            eff = theta_g + on_grid(auth) * (on_grid(th_hat) - theta_g)
            target = eff + self.L * e_g
        resid = self.dmp.fit_cycle(
            target,
            period=self.period,
            lam=self.lam,
            passes=p.learn_passes,
            n_harmonics=p.n_harmonics if p.mode == "ilc" else None,
        )
        _ = resid
        pspec = np.fft.rfft(pattern)
        pspec[p.n_harmonics + 1 :] = 0.0
        pat = np.fft.irfft(pspec, M)
        pat_vel = np.fft.irfft(pspec * 1j * harm * omega, M)
        # noise of the pilot about its own pattern: robust (MAD), so that a seam or a
        # distortion in one part of the cycle does not widen the gate's tolerance
        res_pos = _robust_sigma(pattern - pat)
        dpat = np.gradient(pattern, self.grid) * omega
        res_vel = _robust_sigma(dpat - pat_vel)
        change = float(np.max(np.abs(pat - self.prev_pattern)))
        gated = bool(np.mean(auth) < 0.5)
        return _LearnResult(self.dmp.w, target, pat, pat_vel, change, (res_pos, res_vel), time.perf_counter() - t_start, gated, self.dmp.tables)


def _robust_sigma(x: np.ndarray) -> float:
    """Standard deviation estimated from the median absolute deviation."""
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def _lowpass(y: np.ndarray, n_harmonics: int) -> np.ndarray:
    """One period of y with only its first ``n_harmonics`` harmonics."""
    spec = np.fft.rfft(y)
    spec[n_harmonics + 1 :] = 0.0
    return np.fft.irfft(spec, y.size)


def _spectral_derivative(y: np.ndarray, omega: float) -> np.ndarray:
    """d/dt of one period of y sampled uniformly in phase, for a cycle at angular frequency omega."""
    spec = np.fft.rfft(y)
    return np.fft.irfft(spec * 1j * np.arange(spec.size) * omega, y.size)


def make_predictor(mode: str = "ilc", *, dt: float = 1e-3, **overrides):
    """A predictor by mode name (``ilc``, ``paper`` or ``robust``) with optional PredictorParams overrides."""
    return predictor_for(PredictorParams(mode=mode, **overrides), dt=dt)


def predictor_for(params: PredictorParams, dmp: DmpParams | None = None, *, dt: float = 1e-3, learn_async: Callable | None = None):
    """The predictor of ``params.mode``: a :class:`DmpPredictor` (``ilc``, ``paper``) or a
    :class:`~backend.control.robust.RobustPredictor` (``robust``)."""
    if params.mode == "robust":
        from .robust import RobustPredictor

        return RobustPredictor(params, dt=dt, learn_async=learn_async)
    return DmpPredictor(params, dmp, dt=dt, learn_async=learn_async)

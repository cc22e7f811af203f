"""The robust interaction predictor (mode ``robust``): the pilot now, plus a learned lead on a continuous phase.

    theta_hat_h(t)  = theta(t) + e_hat(t) + a(t) delta(phi(t))
    dtheta_hat_h(t) = dtheta(t) + de_hat(t) + a(t) omega(t) delta'(phi(t))

* e_hat = theta_h - theta, the pilot's lead over the exoskeleton now, from the
  measured interaction torque through the *estimated* coupling (eq. 13 with
  k_c_hat, k_b_hat: k_b_hat e' + k_c_hat e = tau_h, integrated exactly for tau_h
  held over a tick), or from the pilot's own angle (``error_source="angle"``).
* phi, omega: a :class:`~backend.control.phase.PhaseEstimator` (continuous,
  heel strikes only as corrections).
* delta(phi): the lead the exoskeleton needs to carry its own residual dynamics,
  learned once per cycle of the *estimated* phase by a Q-filtered, repeatability-
  scheduled iterative-learning update (docs/ROBUSTNESS.md derives it):

      D_{n+1,k} = D^applied_{n,k} + L rho_k E_{n,k}      (k <= min(n_harmonics, q_cutoff_hz T); 0 above: the Q-filter)

  E_n,k: harmonic k of the cycle's error, from tau_h on the phase grid (sub-tick
  linear interpolation of each tick's phase); D^applied: the lead actually
  applied (gate and changeover included); L = learn_scale * Gains.learn_gain
  (learn_scale 0.5: half the dead-beat gain); rho_k = |<E_k>|^2 / <|E_k|^2>,
  exponentially averaged over cycles, is 1 for an error that repeats and -> 0 for
  one whose harmonic turns at random from cycle to cycle (jitter, noise).
* a: the lead gate.  It drops to 0 at once while the phase estimate is in doubt
  (an irregular heel-strike report, until a regular one) or when |e_hat| exceeds
  ``lead_gate_floor + lead_gate_k * (largest error of the last learned cycle)``
  and recovers over ``gate_recover``; learning then starts from the lead applied.

With delta = 0 eq. 6 gives tau_hat = tau_h (exactly, for k_s = k_c_hat, k_d =
k_b_hat): the pilot's own torque again, the 2x of a replaying predictor and no
more (docs/PAPER.md); what beats 2x is delta.
"""

from __future__ import annotations

import itertools
import math
from typing import Callable, NamedTuple

import numpy as np

from ..gains import Gains
from ..params import ParameterError
from ..types import PlantState, Prediction
from .phase import PhaseEstimator, PhaseParams

__all__ = ["RobustPredictor", "StateSnapshot", "STATE_FORMAT", "STATE_VERSION", "read_state_file", "write_state_file"]

TWO_PI = 2.0 * math.pi
STATE_FORMAT = "mipexo-predictor-state"
STATE_VERSION = 1


def _wrap(y) -> list:
    y = list(map(float, y))
    return y + y[:2]  # index i + 1 always exists


class RobustPredictor:
    """See the module docstring.

    Args:
        params: a :class:`~backend.control.predictor.PredictorParams` with ``mode="robust"``.
        dt: control period (s).
        learn_async: optional ``submit(fn) -> handle`` (``done()``, ``result()``) to learn off the control thread.
    """

    def __init__(self, params, *, dt: float = 1e-3, learn_async: Callable | None = None) -> None:
        self.params = params
        self.dt = float(dt)
        self.learn_async = learn_async
        p = params
        self.phase = PhaseEstimator(
            PhaseParams(
                period0=p.nominal_period, k_phase=p.phase_k, k_freq=p.freq_k, slew=p.phase_slew,
                min_period=p.min_period, max_period=p.max_period,
            )
        )
        self._M = p.grid
        self._grid = np.arange(self._M) * (TWO_PI / self._M)
        self._cap = int(math.ceil(p.max_period / self.dt)) + 2  # an over-long cycle is not learned from
        self._initial: dict | None = None
        self.reset()

    # -- state -----------------------------------------------------------------------
    def reset(self) -> None:
        p = self.params
        M = self._M
        self._spec = np.zeros(M // 2 + 1, dtype=complex)  # D_k: the lead's harmonics
        self._mean = np.zeros(M // 2 + 1, dtype=complex)  # <E_k>
        self._power = np.zeros(M // 2 + 1)  # <|E_k|^2>
        self._e_max = math.inf
        self._g = p.now_gain
        omega = None
        if self._initial is not None:
            st = self._initial
            self._spec = np.array(st["lead_re"], dtype=float) + 1j * np.array(st["lead_im"], dtype=float)
            self._mean = np.array(st["mean_re"], dtype=float) + 1j * np.array(st["mean_im"], dtype=float)
            self._power = np.array(st["power"], dtype=float)
            self._e_max = float(st["e_max"])
            omega = float(st["omega"])
        self.phase.reset(omega=omega)
        self._set_tables(self._spec, blend=0)
        self._buf: list[tuple] = []
        self._irregular0 = 0
        self._pending = None
        self._a = 1.0
        self._e, self._e_ok = 0.0, False
        kc, kb = p.k_c_hat, p.k_b_hat
        self._decay = math.exp(-kc / kb * self.dt) if kb > 0 else 0.0
        self.cycles_learned = 0
        self.skipped_cycles = 0
        self.gate_events = 0
        self.learn_seconds: list[float] = []
        self.authority_sum = 0.0
        self.ticks = 0

    @property
    def lead_authority(self) -> float:
        """Mean lead authority a over the ticks so far."""
        return self.authority_sum / self.ticks if self.ticks else 0.0

    def _set_tables(self, spec: np.ndarray, *, blend: int) -> None:
        M = self._M
        d = np.fft.irfft(spec, M)
        dd = np.fft.irfft(spec * 1j * np.arange(spec.size), M)  # d delta / d phi
        new = (_wrap(d), _wrap(dd))
        if blend > 0 and hasattr(self, "_tab"):
            self._old, self._mix, self._mix_rate = self._tab, 0.0, 1.0 / blend
        else:
            self._old = None
        self._tab = new
        self._scale = M / TWO_PI

    # -- per tick ------------------------------------------------------------------------
    def step(self, state: PlantState, dt: float, gains: Gains) -> Prediction:
        p = self.params
        if self._pending is not None and self._pending.done():
            self._apply(self._pending.result())
            self._pending = None
        ph = self.phase
        if ph.step(state.t, dt, state.gait_event):  # 0/1: step only tests its truth
            self._end_cycle(gains)
        # the pilot's lead over the exoskeleton now
        tau_h = state.tau_h
        if tau_h != tau_h or p.error_source == "angle":  # tau_h != tau_h: NaN, no torque sensor
            e, de = state.theta_h - state.theta, state.dtheta_h - state.dtheta
            ok = not (math.isnan(e) or math.isnan(de))
        else:
            kc, kb = p.k_c_hat, p.k_b_hat
            if not self._e_ok:
                self._e, self._e_ok = tau_h / kc, True
            decay = self._decay
            self._e = e = self._e * decay + (1.0 - decay) * tau_h / kc
            de = (tau_h - kc * e) / kb if kb > 0 else 0.0
            ok = True
        phi = ph.phi
        phi_w = phi % TWO_PI
        x = phi_w * self._scale
        i = int(x)
        fr = x - i
        td, tdd = self._tab
        d = td[i] + fr * (td[i + 1] - td[i])
        dd = tdd[i] + fr * (tdd[i + 1] - tdd[i])
        if self._old is not None:  # changeover from the last cycle's lead
            od, odd = self._old
            m = self._mix + self._mix_rate
            if m >= 1.0:
                self._old = None
            else:
                self._mix = m
                d = od[i] + fr * (od[i + 1] - od[i]) + m * (d - od[i] - fr * (od[i + 1] - od[i]))
                dd = odd[i] + fr * (odd[i + 1] - odd[i]) + m * (dd - odd[i] - fr * (odd[i + 1] - odd[i]))
        if not ok:  # nothing tells where the pilot is: SAC
            self._buf.append((phi, math.nan, 0.0, math.nan))
            return Prediction(phi_w, ph.omega, state.theta, state.dtheta, 0.0)
        # the lead gate
        a = self._a
        if not ph.confident or abs(e) > p.lead_gate_floor + p.lead_gate_k * self._e_max:
            if a > 0.0:
                self.gate_events += 1
            a = 0.0
        elif a < 1.0:
            a = 1.0 if p.gate_recover <= 0 else min(1.0, a + dt / p.gate_recover)
        self._a = a
        self.authority_sum += a
        self.ticks += 1
        lead = a * d
        buf = self._buf
        if len(buf) < self._cap:
            buf.append((phi, e, lead, tau_h))
        g = self._g
        omega = ph.omega
        return Prediction(phi_w, omega, state.theta + g * e + lead, state.dtheta + g * de + a * omega * dd, 1.0)

    # -- per cycle of the estimated phase ------------------------------------------------------
    def _end_cycle(self, gains: Gains) -> None:
        buf, self._buf = self._buf, []
        irregular, self._irregular0 = self.phase.irregular - self._irregular0, self.phase.irregular
        if irregular:  # the phase of this cycle is not to be trusted: keep the lead, learn from the next
            self.skipped_cycles += 1
            return
        base = TWO_PI * (self.phase.cycle - 1)
        job = _LeadJob(self, buf, base, gains.learn_gain)
        if self.learn_async is None:
            self._apply(job())
        else:
            self._pending = self.learn_async(job)

    def _apply(self, res: dict | None) -> None:
        if res is None:
            self.skipped_cycles += 1
            return
        self._spec, self._mean, self._power = res["spec"], res["mean"], res["power"]
        self._e_max = res["e_max"]
        if self.params.now_gain_schedule:
            self._g = self.params.now_gain * (self._g + 0.5 * (res["gait_fraction"] - self._g))
        blend = int(self.params.changeover * TWO_PI / max(self.phase.omega, 1e-3) / self.dt)
        self._set_tables(self._spec, blend=blend)
        self.cycles_learned += 1
        self.learn_seconds.append(res["seconds"])

    # -- warm start ------------------------------------------------------------------------------
    def snapshot(self) -> "StateSnapshot":
        """The learned state's references, taken in O(1) (no copy): call it where the predictor is not stepped
        (between two ticks, in the control thread), then :meth:`to_state` from it anywhere.

        Safe because learning never changes the arrays in place: ``_apply`` replaces them
        (and runs in :meth:`step`), so the references taken between two ticks stay one
        consistent cycle's state while the predictor goes on learning.
        """
        return StateSnapshot(self._spec, self._mean, self._power, self._e_max, self.phase.omega, self.cycles_learned)

    def settle(self, timeout: float = 2.0) -> bool:
        """Apply a learning result still in flight (``learn_async``); only while the predictor is not stepped
        (a stopped trial).  Returns True if one was applied."""
        pend, self._pending = self._pending, None
        if pend is None:
            return False
        self._apply(pend.result(timeout))
        return True

    def to_state(self, meta: dict | None = None, *, snapshot: "StateSnapshot | None" = None) -> dict:
        """The learned state as a JSON-able dict (versioned; ``meta`` names the pilot/leg it was learned on).

        ``snapshot``: a :meth:`snapshot` taken earlier (the live engine takes it between two
        ticks and builds the dict in its command thread); default: the state now.
        """
        s = snapshot or self.snapshot()
        return {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "kind": "robust",
            "grid": self._M,
            "n_harmonics": self.params.n_harmonics,
            "meta": meta or {},
            "omega": s.omega,
            "lead_re": s.spec.real.tolist(),
            "lead_im": s.spec.imag.tolist(),
            "mean_re": s.mean.real.tolist(),
            "mean_im": s.mean.imag.tolist(),
            "power": s.power.tolist(),
            "e_max": s.e_max if math.isfinite(s.e_max) else 1e9,
            "cycles_learned": s.cycles_learned,
        }

    def from_state(self, state: dict, *, expect_meta: dict | None = None) -> None:
        """Start every following trial (each ``reset``) from ``state``; a mismatched state raises ParameterError."""
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ParameterError("warm-start", state.get("format") if isinstance(state, dict) else type(state).__name__, f"a {STATE_FORMAT!r} file")
        if state.get("version") != STATE_VERSION:
            raise ParameterError("warm-start.version", state.get("version"), f"{STATE_VERSION} (this mipexo's format)")
        if state.get("kind") != "robust" or state.get("grid") != self._M:
            raise ParameterError("warm-start.kind", (state.get("kind"), state.get("grid")), f"('robust', {self._M}): a state of this predictor")
        for key, want in (expect_meta or {}).items():
            got = state.get("meta", {}).get(key)
            if got != want:
                raise ParameterError(f"warm-start.meta.{key}", got, f"{want!r}: the state was learned on another {key}")
        self._initial = state
        self.reset()


class StateSnapshot(NamedTuple):
    """References to one consistent learned state (:meth:`RobustPredictor.snapshot`)."""

    spec: np.ndarray
    """D_k, the lead's harmonics."""
    mean: np.ndarray
    """<E_k>, the averaged error harmonics."""
    power: np.ndarray
    """<|E_k|^2>."""
    e_max: float
    """Largest error of the last learned cycle (rad)."""
    omega: float
    """The phase estimate's frequency (rad/s)."""
    cycles_learned: int


class _LeadJob:
    """One cycle's lead update, on copies only (safe in another thread)."""

    def __init__(self, pred: RobustPredictor, buf: list, base: float, learn_gain: float) -> None:
        self.p = pred.params
        self.buf, self.base, self.M, self.dt = buf, base, pred._M, pred.dt
        self.grid = pred._grid
        self.L = self.p.learn_scale * learn_gain
        self.mean, self.power = pred._mean.copy(), pred._power.copy()

    def __call__(self) -> dict | None:
        import time

        t0 = time.perf_counter()
        p, M = self.p, self.M
        n = len(self.buf)
        if n < 16:
            return None
        # rows (phi, e, lead, tau_h) -> (4, n): fromiter over the flattened rows is ~2x np.array of tuples
        data = np.fromiter(itertools.chain.from_iterable(self.buf), dtype=float, count=4 * n).reshape(n, 4).T
        ph = data[0] - self.base
        if np.any(np.isnan(data[1])) or ph.min() < -0.5 or ph.max() > TWO_PI + 0.5:
            return None  # sensor gaps or a re-lock inside the cycle: not a clean cycle
        gaps = np.diff(np.sort(np.concatenate([ph % TWO_PI, [TWO_PI + (ph.min() % TWO_PI)]])))
        if gaps.max() > 0.3:
            return None
        omega = TWO_PI / (n * self.dt)
        period = n * self.dt
        if not (p.min_period <= period <= p.max_period):
            return None
        on_grid = lambda y: np.interp(self.grid, ph % TWO_PI, y, period=TWO_PI)  # noqa: E731
        E = np.fft.rfft(on_grid(data[1]))
        D = np.fft.rfft(on_grid(data[2]))
        b = p.coherence_rate
        mean = (1.0 - b) * self.mean + b * E
        power = (1.0 - b) * self.power + b * (E.real**2 + E.imag**2)
        rho = (mean.real**2 + mean.imag**2) / np.maximum(power, 1e-300)
        rho = np.where(power > 0, rho, 1.0)
        # the Q-filter: harmonics up to n_harmonics and q_cutoff_hz (above, the loop's phase is not known well enough)
        kq = max(1, min(p.n_harmonics, int(p.q_cutoff_hz * period)))
        spec = D + self.L * rho * E
        spec[kq + 1 :] = 0.0
        Eq = E.copy()
        Eq[kq + 1 :] = 0.0
        e_max = float(np.max(np.abs(np.fft.irfft(Eq, M))))
        # how much of the cycle's interaction torque is gait-locked (harmonics up to kq) rather than broadband
        tau = data[3]
        if np.any(np.isnan(tau)):
            frac = 1.0
        else:
            Tk = np.fft.rfft(tau - tau.mean())[1 : kq + 1]
            p_gait = 2.0 * float(np.sum(Tk.real**2 + Tk.imag**2)) / n**2
            p_all = float(np.var(tau))
            frac = min(1.0, p_gait / p_all) if p_all > 0 else 1.0
        _ = omega
        return {"spec": spec, "mean": mean, "power": power, "e_max": e_max, "gait_fraction": frac, "seconds": time.perf_counter() - t0}


def write_state_file(path, state: dict) -> None:
    """Write a predictor state (``to_state()``) as JSON (not on the control thread: it touches the disk)."""
    import json
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(state, indent=1))


def read_state_file(path) -> dict:
    """Read a predictor state file; an unreadable or non-JSON file raises ParameterError naming it."""
    import json
    from pathlib import Path

    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ParameterError("warm-start", str(path), f"a readable {STATE_FORMAT!r} JSON file", str(exc)) from None

"""The rhythmic DMP of Sec. 2.1.1: limit-cycle oscillator (eq. 1, sign corrected),
transformation system (eq. 2), forcing term (eqs. 3-4) and incremental LWR (Alg. 1).

Pure kernel functions do the maths; :class:`Oscillator` and :class:`RhythmicDmp`
are thin stateful wrappers whose per-tick methods use scalar ``math`` only
(a numpy call costs ~1 us, a tick has a 15 us budget).  The forcing term
f(phi, z, u) is linear in the features, so its two phase-dependent
coefficients are tabulated after each learning step and interpolated per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import Validated, choice, param

__all__ = [
    "DmpParams",
    "Oscillator",
    "RhythmicDmp",
    "periodic_basis",
    "lwr_update",
    "lwr_batch",
    "wrap_phase",
]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class DmpParams(Validated):
    """Structure of the rhythmic DMP (not changed during a trial)."""

    n_kernels: int = param(25, lo=2, hi=500, doc="number of kernels N (eq. 3); the paper uses 25")
    width: float = param(2.5, lo=0.01, hi=1e4, lo_open=False, doc="kernel width h_i as a multiple of N (h = width * N)")
    beta: float = param(10.0, lo=0.0, hi=1e3, lo_open=True, doc="beta of eq. 2")
    theta_m: float = param(0.0, lo=-math.pi, hi=math.pi, unit="rad", doc="baseline theta_m of eq. 2")
    mu: float = param(1.0, lo=0.0, hi=100.0, lo_open=True, doc="oscillator mu of eq. 1")
    k: float = param(1.0, lo=0.0, hi=100.0, lo_open=True, doc="oscillator k of eq. 1 (frequency k / tau)")
    E0: float = param(0.5, lo=0.0, hi=100.0, lo_open=True, doc="oscillator target energy E0 of eq. 1")
    features: str = choice("zu", ("zu", "paper"), doc="local-model features: [z, k u] (exact for a sine) or [z, sqrt(E0)] (eq. 3 as printed)")
    p0: float = param(1e4, lo=1e-6, hi=1e12, doc="initial RLS covariance P_i = p0 I at each learning pass")
    psi_min: float = param(1e-3, lo=0.0, hi=1.0, doc="skip kernels with psi_i below this (no covariance wind-up)")
    table_size: int = param(2048, lo=64, hi=1 << 16, doc="phase grid of the tabulated forcing coefficients")


def wrap_phase(phi):
    """Phase in [0, 2 pi)."""
    return np.mod(phi, TWO_PI)


def periodic_basis(phi, centres, h):
    """psi_i(phi) = exp(h (cos(phi - c_i) - 1)) (eq. 4 with the seam-free periodic kernel).

    Args:
        phi: phases, shape (M,) or scalar (rad).
        centres: c_i, shape (N,) (rad).
        h: width parameter h_i (scalar or (N,)).
    Returns:
        psi, shape (M, N).
    """
    phi = np.atleast_1d(np.asarray(phi, dtype=float))
    return np.exp(h * (np.cos(phi[:, None] - centres[None, :]) - 1.0))


def lwr_update(w, P, psi, x, y, lam, psi_min):
    """One sample of receptive-field weighted RLS for all kernels at once (Alg. 1, lines 6-7).

    P_i <- (1/lam) (P_i - P_i x x^T P_i / (lam/psi_i + x^T P_i x));   w_i <- w_i + psi_i P_i x e_i,
    with e_i = y - w_i^T x.  The covariance is updated first (the gain form of RLS);
    Alg. 1 as printed omits psi_i in line 6 (docs/PAPER.md).  Kernels with psi_i < psi_min
    are skipped so that their covariance does not wind up under forgetting.

    Args:
        w: (N, 2) weights, updated in place.
        P: (N, 2, 2) covariances, updated in place.
        psi: (N,) activations at this sample.
        x: (2,) features z~.
        y: target f_g (eq. 5).
    Returns:
        (N,) prediction errors e_i before the update.
    """
    e = y - w @ x
    act = psi >= psi_min
    if not np.any(act):
        return e
    Pa = P[act]
    Px = Pa @ x  # (n, 2)
    denom = lam / psi[act] + Px @ x  # (n,)
    Pa = (Pa - Px[:, :, None] * Px[:, None, :] / denom[:, None, None]) / lam
    P[act] = Pa
    w[act] += (psi[act] * e[act])[:, None] * (Pa @ x)
    return e


def lwr_batch(w0, psi, X, y, lam, p0, psi_min):
    """The result of running :func:`lwr_update` over all samples, from P_i = p0 I, in closed form.

    RLS with forgetting minimises, per kernel i over its active samples r = 1..n_i,
        lam^n_i |w - w0|^2 / p0 + sum_r lam^(n_i - r) psi_r (y_r - w^T x_r)^2,
    so  P^-1 = lam^n_i I / p0 + sum_r lam^(n_i - r) psi_r x_r x_r^T  and
        w = P (lam^n_i w0 / p0 + sum_r lam^(n_i - r) psi_r x_r y_r).
    Identical to the incremental recursion of Alg. 1 (a test checks it to rounding),
    vectorised over kernels and samples: ~100x faster than the sample loop.

    Args:
        w0: (N, 2) weights before the pass.
        psi: (M, N) activations; X: (M, 2) features; y: (M,) targets f_g.
    Returns:
        (N, 2) weights after the pass.
    """
    active = psi >= psi_min
    n = active.sum(axis=0)  # (N,)
    r = np.cumsum(active, axis=0)  # 1-based position of each active sample within its kernel
    weight = np.where(active, psi * lam ** (n[None, :] - r), 0.0)  # (M, N)
    decay = lam**n / p0  # (N,)
    A = np.einsum("mn,mi,mj->nij", weight, X, X) + decay[:, None, None] * np.eye(2)[None]
    b = np.einsum("mn,mi,m->ni", weight, X, y) + decay[:, None] * w0
    return np.linalg.solve(A, b[..., None])[..., 0]


class Oscillator:
    """Limit-cycle oscillator, eq. 1 with the sign corrected (docs/PAPER.md):

        tau z' = -(mu/E0)(E - E0) z - k^2 u,   tau u' = z,   E = (z^2 + k^2 u^2)/2.

    On the limit cycle it turns at omega = k / tau.  The phase is reported as
    phi = atan2(-z, k u) in [0, 2 pi), which *grows* with time (the paper's
    atan2(z, k u) runs backwards with this sign convention; kernels do not care).
    A step is an exact rotation by omega dt followed by the energy-restoring
    term, so a trajectory on the limit cycle keeps its energy to rounding.
    """

    def __init__(self, params: DmpParams, period: float = 1.0) -> None:
        self.p = params
        self.z = 0.0
        self.ku = math.sqrt(2.0 * params.E0)
        self.set_period(period)

    # -- state ---------------------------------------------------------------
    @property
    def u(self) -> float:
        return self.ku / self.p.k

    @property
    def energy(self) -> float:
        return 0.5 * (self.z * self.z + self.ku * self.ku)

    @property
    def phi(self) -> float:
        phi = math.atan2(-self.z, self.ku)
        return phi + TWO_PI if phi < 0.0 else phi

    def set_period(self, period: float) -> None:
        """tau from a gait period T: omega = k / tau = 2 pi / T (Alg. 1, line 2)."""
        self.period = float(period)
        self.omega = TWO_PI / self.period
        self.tau = self.p.k / self.omega
        self._rot_dt = None

    def set_state(self, z: float, u: float) -> None:
        self.z = float(z)
        self.ku = float(u) * self.p.k

    def reset_phase(self, phi: float = 0.0) -> None:
        """Put the oscillator at phase ``phi`` on its current energy level (gait event)."""
        r = math.sqrt(max(2.0 * self.energy, 1e-12))
        self.z = -r * math.sin(phi)
        self.ku = r * math.cos(phi)

    def step(self, dt: float) -> float:
        """Advance by ``dt``; returns the new phase."""
        if self._rot_dt != dt:
            a = self.omega * dt
            self._c, self._s, self._rot_dt = math.cos(a), math.sin(a), dt
        c, s = self._c, self._s
        z, ku = self.z, self.ku
        # harmonic part: (ku, z) turns clockwise at omega (phi = atan2(-z, ku) grows)
        z, ku = c * z - s * ku, c * ku + s * z
        # energy-restoring part of eq. 1 (sign corrected), exact in z for frozen E
        E0 = self.p.E0
        E = 0.5 * (z * z + ku * ku)
        z *= math.exp(-(self.p.mu / E0) * (E - E0) * dt / self.tau)
        self.z, self.ku = z, ku
        phi = math.atan2(-z, ku)
        return phi + TWO_PI if phi < 0.0 else phi


class RhythmicDmp:
    """Transformation system (eq. 2) with the forcing term of eq. 3 and LWR (Alg. 1).

        tau theta_hat' = beta (theta_m - theta_hat) + f,
        f = sum_i psi_i w_i^T z~ / sum_i psi_i,   z~ = [z, k u] or [z, sqrt(E0)].

    The phase comes from outside (an :class:`Oscillator`), so several DMPs (one
    per joint) can share one phase.  ``step`` integrates eq. 2 exactly for a
    forcing term linear over the step (first-order hold), so a learned
    trajectory is reproduced without the O(dt) lag of an Euler step.
    """

    def __init__(self, params: DmpParams) -> None:
        self.p = params
        n = params.n_kernels
        self.centres = np.linspace(0.0, TWO_PI, n, endpoint=False)
        self.h = params.width * n
        self.w = np.zeros((n, 2))
        self._grid = np.linspace(0.0, TWO_PI, params.table_size + 1)
        self._psi_grid = periodic_basis(self._grid, self.centres, self.h)
        self._retabulate()
        self.theta_hat = params.theta_m
        self.dtheta_hat = 0.0
        self._f = None
        self._old = None  # (ta, tb) of the weights being replaced
        self._mix = 1.0
        self._mix_rate = 1.0
        self._decay_key: tuple | None = None  # (tau, dt) of the cached (a, exp(-a dt)) of step()
        self._a = self._ead = 0.0

    # -- features and forcing ----------------------------------------------
    def features(self, z, ku):
        """z~ of eq. 3 for oscillator states (z, k u); arrays or scalars -> (..., 2)."""
        z = np.asarray(z, dtype=float)
        second = np.asarray(ku, dtype=float) if self.p.features == "zu" else np.full_like(z, math.sqrt(self.p.E0))
        return np.stack([z, second], axis=-1)

    @property
    def tables(self) -> tuple[list, list]:
        """The tabulated forcing coefficients (a, b) of the current weights."""
        return self._ta, self._tb

    def _retabulate(self) -> None:
        psi = self._psi_grid
        coef = psi @ self.w / psi.sum(axis=1, keepdims=True)  # (T+1, 2)
        coef = np.vstack([coef, coef[1:2]])  # wrapped: index i + 1 always exists, even at phi = 2 pi
        self._ta = coef[:, 0].tolist()
        self._tb = coef[:, 1].tolist()
        self._scale = self.p.table_size / TWO_PI

    def set_weights(self, w: np.ndarray, changeover: int = 0, tables: tuple[list, list] | None = None) -> None:
        """Replace the weights, blending the forcing term from old to new over ``changeover`` steps.

        A blend instead of a switch: a step in f is a step in theta_hat' and in
        the eq. 6 torque the pilot feels.  ``tables`` are the forcing tables of
        ``w`` if already computed (by a learning worker: re-tabulating costs
        ~0.4 ms, too much for the control thread).
        """
        old = (self._ta, self._tb)
        self.w = np.array(w, dtype=float)
        if tables is None:
            self._retabulate()
        else:
            self._ta, self._tb = tables
        if changeover > 0:
            self._old, self._mix, self._mix_rate = old, 0.0, 1.0 / changeover

    def forcing(self, phi: float, z: float, ku: float) -> float:
        """f(phi) of eq. 3, from the tabulated coefficients (linear interpolation)."""
        x = phi * self._scale
        i = int(x)
        fr = x - i
        ta, tb = self._ta, self._tb
        a = ta[i] + fr * (ta[i + 1] - ta[i])
        b = tb[i] + fr * (tb[i + 1] - tb[i])
        if self._old is not None:  # changeover in progress: advance the blend once per call
            oa, ob = self._old
            m = self._mix + self._mix_rate
            if m >= 1.0:
                self._old, m = None, 1.0
            else:
                a = oa[i] + fr * (oa[i + 1] - oa[i]) + m * (a - oa[i] - fr * (oa[i + 1] - oa[i]))
                b = ob[i] + fr * (ob[i + 1] - ob[i]) + m * (b - ob[i] - fr * (ob[i + 1] - ob[i]))
            self._mix = m
        return a * z + b * (ku if self.p.features == "zu" else self._sqrtE0)

    @property
    def _sqrtE0(self) -> float:
        return math.sqrt(self.p.E0)

    def forcing_exact(self, phi, z, ku):
        """f of eq. 3 evaluated directly (vectorised; for tests and offline use)."""
        psi = periodic_basis(phi, self.centres, self.h)
        x = self.features(np.atleast_1d(z), np.atleast_1d(ku))
        return np.sum(psi * (x @ self.w.T), axis=1) / psi.sum(axis=1)

    # -- integration ---------------------------------------------------------
    def reset(self, theta_hat: float, f: float | None = None) -> None:
        self.theta_hat = float(theta_hat)
        self.dtheta_hat = 0.0
        self._f = f

    def step(self, phi: float, z: float, ku: float, dt: float, tau: float) -> tuple[float, float]:
        """Advance eq. 2 by ``dt`` to the phase ``phi`` (already advanced); returns (theta_hat, dtheta_hat)."""
        if self._old is None:  # forcing(), inlined (no changeover in progress)
            x = phi * self._scale
            i = int(x)
            fr = x - i
            ta, tb = self._ta, self._tb
            a = ta[i] + fr * (ta[i + 1] - ta[i])
            b = tb[i] + fr * (tb[i + 1] - tb[i])
            f1 = a * z + b * (ku if self.p.features == "zu" else self._sqrtE0)
        else:
            f1 = self.forcing(phi, z, ku)
        f0 = f1 if self._f is None else self._f
        beta, thm = self.p.beta, self.p.theta_m
        if self._decay_key != (tau, dt):  # a = beta / tau and exp(-a dt): once per period
            a = beta / tau
            self._decay_key, self._a, self._ead = (tau, dt), a, math.exp(-a * dt)
        a, ead = self._a, self._ead
        # theta' = a (x*(t) - theta), x* = theta_m + f / beta, linear over the step
        x0 = thm + f0 / beta
        r = (f1 - f0) / (beta * dt)
        th = x0 + r * dt - r / a + (self.theta_hat - x0 + r / a) * ead
        self.theta_hat = th
        self.dtheta_hat = (beta * (thm - th) + f1) / tau
        self._f = f1
        return th, self.dtheta_hat

    # -- learning ---------------------------------------------------------------
    def forcing_target(self, theta_d, dtheta_d, tau: float):
        """f_g = tau theta_d' - beta (theta_m - theta_d), eq. 5."""
        return tau * np.asarray(dtheta_d) - self.p.beta * (self.p.theta_m - np.asarray(theta_d))

    def learn(self, phi, z, ku, f_g, *, lam: float = 1.0, passes: int = 1, eps: float = 0.0, incremental: bool = False) -> float:
        """Incremental LWR (Alg. 1) over samples (phi_j, z~_j, f_g,j), starting from the current weights.

        Each pass restarts the covariances at p0 I (the weights carry the history,
        Alg. 1 line 3) and runs the RLS update of :func:`lwr_update` sample by
        sample (``incremental=True``) or its exact closed form :func:`lwr_batch`
        (default: the same weights to rounding, ~100x faster).  Passes repeat until the weighted RMS residual is below ``eps``
        (Alg. 1 line 8) or ``passes`` is reached.

        Returns:
            the weighted RMS residual of f after learning.
        """
        phi = np.asarray(phi, dtype=float)
        psi = periodic_basis(phi, self.centres, self.h)
        X = self.features(z, ku)
        f_g = np.asarray(f_g, dtype=float)
        n = self.p.n_kernels
        resid = math.inf
        for _ in range(max(1, passes)):
            if incremental:
                P = np.broadcast_to(np.eye(2) * self.p.p0, (n, 2, 2)).copy()
                for j in range(len(f_g)):
                    lwr_update(self.w, P, psi[j], X[j], f_g[j], lam, self.p.psi_min)
            else:
                self.w = lwr_batch(self.w, psi, X, f_g, lam, self.p.p0, self.p.psi_min)
            pred = np.sum(psi * (X @ self.w.T), axis=1) / psi.sum(axis=1)
            resid = float(np.sqrt(np.mean((pred - f_g) ** 2)))
            if resid < eps:
                break
        self._retabulate()
        return resid

    def fit_cycle(self, theta_d, *, period: float, osc_params: DmpParams | None = None, lam: float = 1.0, passes: int = 1, n_harmonics: int | None = None) -> float:
        """Learn one periodic cycle ``theta_d`` sampled on a uniform phase grid [0, 2 pi).

        The derivative is taken spectrally (exact for a periodic signal); the
        features are those of the oscillator on its limit cycle.

        Args:
            theta_d: (M,) target angles at phases 2 pi j / M (rad).
            period: the cycle's period T (s); tau = k T / (2 pi).
            n_harmonics: low-pass the target to this many harmonics (None: keep all).
        """
        theta_d = np.asarray(theta_d, dtype=float)
        M = theta_d.size
        spec = np.fft.rfft(theta_d)
        if n_harmonics is not None:
            spec[n_harmonics + 1 :] = 0.0
        theta_d = np.fft.irfft(spec, M)
        omega = TWO_PI / period
        dtheta_d = np.fft.irfft(spec * 1j * np.arange(spec.size) * omega, M)
        phi = np.arange(M) * (TWO_PI / M)
        r = math.sqrt(2.0 * self.p.E0)
        z, ku = -r * np.sin(phi), r * np.cos(phi)
        tau = self.p.k / omega
        return self.learn(phi, z, ku, self.forcing_target(theta_d, dtheta_d, tau), lam=lam, passes=passes)

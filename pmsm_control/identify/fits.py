"""The identification's estimators: least squares on recorded drive samples (docs/identify.md).

Pure numpy, no I/O. Each returns an ``Estimate``: the value, its standard error
(1 sigma, from the residuals of the fit: what the data's scatter leaves open, not the
sensors' gain errors), and the test that produced it. Symbols of model/pmsm.py
(eqs. 1-4, the package's torque convention T_e = n_p Phi i_q):

- ``fit_line``: y = slope x + intercept, ordinary least squares with standard errors.
- ``fit_resistance``: steady d-axis levels, u_d = R_s i_d + u_e; the slope R_s does not
  see the inverter's voltage error u_e (dead time, device drop), constant for currents
  of one sign (docs/identify.md, "R_s").
- ``fit_rl``: one axis at standstill, the exact zero-order-hold discretisation of
  L di/dt = -R i + u (- e): i[k+1] = a i[k] + b u[k-d] + c' w[k] + c'' w[k+1] + c0 with
  a = exp(-R Ts/L), b = (1 - a)/R; so R = (1 - a)/b, L = -Ts R / ln a (docs/identify.md, "L").
- ``fit_flux``: steady speeds with i_d = 0: u_q - R_s i_q = n_p Phi omega + u_e.
- ``fit_friction``: steady speeds: n_p Phi i_q = B omega + T_c.
- ``fit_inertia``: torque segments: J (omega_end - omega_start) = integral of
  (n_p Phi i_q - B omega - T_c) dt.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Estimate:
    """One identified value: ``value`` +- ``sigma`` (1 sigma), from test ``source``."""

    value: float
    sigma: float
    source: str
    unit: str = ''

    @property
    def relative(self) -> float:
        """sigma / |value| (inf for a zero value)."""
        return self.sigma / abs(self.value) if self.value else math.inf

    def as_dict(self) -> dict:
        return {'value': self.value, 'sigma': self.sigma, 'relative_sigma': _finite(self.relative),
                'source': self.source, 'unit': self.unit}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


class FitError(ValueError):
    """The data cannot give the estimate (too few points, a degenerate design)."""


def lstsq(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """theta, covariance of theta, residual RMS of y = X theta (OLS)."""
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    n, m = X.shape
    if n <= m:
        raise FitError(f'{n} points for {m} unknowns')
    theta, _, rank, _ = np.linalg.lstsq(X, y, rcond=None)
    if rank < m:
        raise FitError('the test signal does not excite every unknown (rank '
                       f'{rank} of {m})')
    r = y - X @ theta
    s2 = float(r @ r) / (n - m)
    cov = s2 * np.linalg.inv(X.T @ X)
    return theta, cov, math.sqrt(float(r @ r) / n)


def arx_iv(i, u, n: int, d: int, valid=None, rounds: int = 3):
    """ARX(n, n) of i[k+1] on i[k..k-n+1], u[k-d..k-d-n+1] and a constant, by
    instrumental variables with an auxiliary model (Young's IV; Ljung, "System
    Identification", 2nd ed., 1999, sec. 7.6): least squares first, then the
    instruments are the *simulated* output of the last fit driven by the known input,
    which the sensor noise does not reach, so the estimate is consistent where
    least squares on noisy currents is biased (its regressors carry the noise).
    Returns (theta, covariance, residual RMS, sample indices k used)."""
    i = np.asarray(i, dtype=float)
    u = np.asarray(u, dtype=float)
    lag = n - 1 + d
    k = np.arange(lag, len(i) - 1)
    if valid is not None:
        v = np.asarray(valid, dtype=bool)
        ok = v[k].copy()
        for j in range(1, lag + 1):
            ok &= v[k - j]
        k = k[ok]

    def cols(x):
        return np.column_stack([x[k - j] for j in range(n)] + [u[k - d - j] for j in range(n)]
                               + [np.ones(len(k))])
    X, y = cols(i), i[k + 1]
    theta, cov, rms = lstsq(X, y)
    for _ in range(rounds):
        sim = i.copy()                    # the auxiliary model, from the measured start
        a, b, c = theta[:n], theta[n:2 * n], theta[-1]
        for m in range(lag, len(i) - 1):
            if valid is not None and not valid[m]:
                continue
            sim[m + 1] = (sum(a[j] * sim[m - j] for j in range(n))
                          + sum(b[j] * u[m - d - j] for j in range(n)) + c)
        if not np.all(np.isfinite(sim)) or np.max(np.abs(sim)) > 1e6 * (np.max(np.abs(i)) + 1):
            break                         # an unstable first fit: keep least squares
        Z = cols(sim)
        ZX = Z.T @ X
        try:
            theta = np.linalg.solve(ZX, Z.T @ y)
        except np.linalg.LinAlgError:
            break
        r = y - X @ theta
        s2 = float(r @ r) / (len(y) - X.shape[1])
        ZXi = np.linalg.inv(ZX)
        cov = s2 * ZXi @ (Z.T @ Z) @ ZXi.T
        rms = math.sqrt(float(r @ r) / len(y))
    return theta, cov, rms, k


def fit_line(x, y) -> tuple[float, float, float, float]:
    """(slope, intercept, se_slope, se_intercept) of y = slope x + intercept."""
    x = np.asarray(x, dtype=float)
    theta, cov, _ = lstsq(np.column_stack([x, np.ones_like(x)]), y)
    return float(theta[0]), float(theta[1]), math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])


def fit_resistance(i_d, u_d, source: str = 'R_s: d-axis DC levels') -> tuple[Estimate, Estimate]:
    """(R_s, u_e) from steady levels: u_d = R_s i_d + u_e (all i_d of one sign)."""
    i_d = np.asarray(i_d, dtype=float)
    if len(i_d) < 2 or np.ptp(i_d) <= 0.0:
        raise FitError('R_s needs two or more distinct current levels')
    if len(i_d) == 2:          # a line through two points: no residual, no standard error
        R = (u_d[1] - u_d[0]) / (i_d[1] - i_d[0])
        return (Estimate(float(R), math.nan, source, 'Ohm'),
                Estimate(float(u_d[0] - R * i_d[0]), math.nan, source, 'V'))
    R, u_e, sR, se = fit_line(i_d, u_d)
    return Estimate(R, sR, source, 'Ohm'), Estimate(u_e, se, source, 'V')


@dataclass(frozen=True)
class RLFit:
    R: Estimate            # small-signal resistance (1 - a)/b
    L: Estimate
    a: float
    b: float
    delay: int             # periods between a command and its effect, as fitted
    rms: float             # residual RMS [A]
    theta: tuple           # all coefficients (a, b, extra..., c0)


def _rl_from(theta, cov, Ts: float) -> tuple[float, float, float, float]:
    a, b = float(theta[0]), float(theta[1])
    if not (0.0 < a < 1.0) or b <= 0.0:
        raise FitError(f'no first-order lag in the response (a = {a:.4g}, b = {b:.4g})')
    R = (1.0 - a) / b
    L = -Ts * R / math.log(a)
    # first-order propagation through (a, b) -> (R, L)
    dR = np.array([-1.0 / b, -(1.0 - a) / b ** 2])
    la = math.log(a)
    dL = np.array([Ts / (b * la) + Ts * (1.0 - a) / (b * a * la ** 2), Ts * (1.0 - a) / (b ** 2 * la)])
    C = cov[:2, :2]
    return R, L, math.sqrt(float(dR @ C @ dR)), math.sqrt(float(dL @ C @ dL))


def fit_rl(i, u, Ts: float, valid=None, delays=(0, 1),
           source: str = 'L: voltage steps at standstill') -> RLFit:
    """First-order ARX of one axis (module docstring) over consecutive samples.

    ``i[k]``, ``u[k]`` (the command answering sample k), by instrumental variables
    (``arx_iv``); ``valid[k]``: sample k and k+1 are consecutive. The delay (0 or 1 period) with
    the smaller residual is taken: a drive that applies a command a period late is
    recognised, not mistaken for a different L.
    """
    best = None
    for d in delays:
        try:
            theta, cov, rms, _ = arx_iv(i, u, 1, d, valid)
            R, L, sR, sL = _rl_from(theta, cov, Ts)
        except FitError:
            continue
        if best is None or rms < best.rms * (1.0 - 1e-9):
            best = RLFit(Estimate(R, sR, source, 'Ohm'), Estimate(L, sL, source, 'H'),
                         float(theta[0]), float(theta[1]), d, rms, tuple(map(float, theta)))
    if best is None:
        raise FitError('no first-order response found in the voltage steps')
    return best


def fit_flux(omega, u_q, i_q, R_s: float, n_p: int,
             source: str = 'Phi: back EMF at constant speeds') -> tuple[Estimate, Estimate]:
    """(Phi, u_e) from steady speeds with i_d = 0: u_q - R_s i_q = n_p Phi omega + u_e."""
    omega = np.asarray(omega, dtype=float)
    if len(omega) < 2 or np.ptp(omega) <= 0.0:
        raise FitError('Phi needs two or more distinct speeds')
    y = np.asarray(u_q, dtype=float) - R_s * np.asarray(i_q, dtype=float)
    x = n_p * omega
    if len(omega) == 2:
        k = (y[1] - y[0]) / (x[1] - x[0])
        return (Estimate(float(k), math.nan, source, 'Wb'),
                Estimate(float(y[0] - k * x[0]), math.nan, source, 'V'))
    k, e, sk, se = fit_line(x, y)
    return Estimate(k, sk, source, 'Wb'), Estimate(e, se, source, 'V')


def fit_friction(omega, torque, source: str = 'B: torque at constant speeds'
                 ) -> tuple[Estimate, Estimate]:
    """(B, T_c) from steady speeds of one sign: torque = B omega + T_c."""
    omega = np.asarray(omega, dtype=float)
    if len(omega) < 2 or np.ptp(omega) <= 0.0:
        raise FitError('friction needs two or more distinct speeds')
    if len(omega) == 2:
        B = (torque[1] - torque[0]) / (omega[1] - omega[0])
        return (Estimate(float(B), math.nan, source, 'N m s/rad'),
                Estimate(float(torque[0] - B * omega[0]), math.nan, source, 'N m'))
    B, Tc, sB, sT = fit_line(omega, torque)
    return Estimate(B, sB, source, 'N m s/rad'), Estimate(Tc, sT, source, 'N m')


def fit_inertia(segments, K_t: float, B: float, T_c: float,
                source: str = 'J: torque steps') -> Estimate:
    """J from segments (t, omega, i_q arrays of one torque step each).

    Per segment J dw = integral (K_t i_q - B omega - T_c sgn omega) dt (trapezoid over
    the samples). J is the least-squares solution over all segments (accelerating and
    decelerating ones together: a friction error then cancels to first order); its
    standard error from the spread of the segments.
    """
    dw, imp = [], []
    for t, w, iq in segments:
        t, w, iq = (np.asarray(a, dtype=float) for a in (t, w, iq))
        if len(t) < 3:
            raise FitError('a torque segment needs three or more samples')
        torque = K_t * iq - B * w - T_c * np.sign(w)
        imp.append(float(np.sum(0.5 * (torque[1:] + torque[:-1]) * np.diff(t))))
        dw.append(float(w[-1] - w[0]))
    dw, imp = np.array(dw), np.array(imp)
    if not np.any(dw):
        raise FitError('the torque steps did not change the speed')
    J = float(dw @ imp / (dw @ dw))
    if len(dw) > 1:
        r = imp - J * dw
        sigma = math.sqrt(float(r @ r) / (len(dw) - 1) / float(dw @ dw))
    else:
        sigma = math.nan
    return Estimate(J, sigma, source, 'kg m^2')


def _logm(A: np.ndarray) -> np.ndarray:
    """Real matrix logarithm by eigendecomposition (distinct eigenvalues, none on the
    negative real axis: a sampled stable system at Ts well below its time constants)."""
    lam, V = np.linalg.eig(A)
    if np.any(np.abs(lam) <= 0.0) or np.any((np.abs(lam.imag) < 1e-12) & (lam.real <= 0.0)):
        raise FitError('the sampled response has no continuous-time equivalent (an eigenvalue '
                       'on the negative real axis: the period is too long for the test)')
    return (V @ np.diag(np.log(lam.astype(complex))) @ np.linalg.inv(V)).real


def _io_L(theta, n: int, Ts: float) -> tuple[float, float]:
    """(L, R/L + slower poles' sum) of the continuous system behind a sampled ARX(n, n)
    i[k+1] = sum a_j i[k-j] + sum b_j u[k-j] (+ c): its observable realisation
    (A_d, B_d, C_d), A_c = log(A_d)/Ts, B_c = (A_d - I)^-1 A_c B_d; the first Markov
    parameter C B_c of i/u is 1/L (the current's initial slope per volt)."""
    a, b = np.asarray(theta[:n]), np.asarray(theta[n:2 * n])
    Ad = np.zeros((n, n))
    Ad[:, 0] = a                     # observable canonical form: x1 = i
    Ad[:-1, 1:] = np.eye(n - 1)
    Bd = b.copy()
    Ac = _logm(Ad) / Ts
    Bc = np.linalg.solve(Ad - np.eye(n), Ac @ Bd)
    inv_L = float(Bc[0])
    if not inv_L > 0.0:
        raise FitError(f'no inductive response in the voltage steps (1/L = {inv_L:.4g})')
    return 1.0 / inv_L, float(-np.trace(Ac))


def fit_l_io(i, u, Ts: float, valid=None, delay: int = 0, order: int = 2,
             source: str = 'L: voltage steps at standstill, rotor free') -> RLFit:
    """L of an axis whose current moves the rotor (the q axis at standstill), from the
    current and voltage alone: the pair (i, omega) of eqs. (1)-(2) is a second-order
    system from u to i, i/u = (s + B/J) / (L s^2 + (R + L B/J) s + R B/J + n_p Psi K_t/J),
    so an ARX(order, order) on i and u is exact for it without a speed measurement (a
    drive's speed at a rocking standstill is mostly encoder quantisation). Back to
    continuous time by the zero-order-hold relation (``_io_L``); L = 1 / the first
    Markov parameter. By instrumental variables (``arx_iv``). R is reported as L times the sum of the continuous poles' rates
    (R/L + B/J: a hair above R). Standard error of L by propagation of the ARX
    coefficients' covariance (numerical Jacobian)."""
    n, d = int(order), int(delay)
    theta, cov, rms, _ = arx_iv(i, u, n, d, valid)
    L, rate = _io_L(theta, n, Ts)
    p0 = theta[:2 * n]
    g = np.zeros(2 * n)
    for j in range(2 * n):
        h = 1e-7 * max(abs(p0[j]), 1e-12)
        p = p0.copy()
        p[j] += h
        g[j] = (_io_L(p, n, Ts)[0] - L) / h
    sL = math.sqrt(max(float(g @ cov[:2 * n, :2 * n] @ g), 0.0))
    return RLFit(Estimate(L * rate, math.nan, source, 'Ohm'), Estimate(L, sL, source, 'H'),
                 float(theta[0]), float(theta[n]), d, rms, tuple(map(float, theta)))

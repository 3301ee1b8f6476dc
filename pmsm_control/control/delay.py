"""Computation-delay compensation: a one-step predictor in front of any control law.

A digital drive samples (i_d, i_q, omega) at t_k, computes the command during the
period and can only apply it from the next PWM update, t_{k+1}: the command
computed from sample k acts over [t_{k+1}, t_{k+2}), one full period late, while
the command of sample k-1, u(k-1), is applied over [t_k, t_{k+1}). The paper's
laws are designed for an undelayed loop; with the paper's gains at Ts = 1 ms one
period of delay destabilises BNTSMC+FTDO (docs/control.md).

The standard remedy (e.g. the "delay compensation" of deadbeat/predictive current
control) is to give the law the state at t_{k+1} instead of the state at t_k: the
predictor computes x_hat(k+1) from the measured x(k), the command u(k-1) already
applied over [t_k, t_{k+1}) and the nominal model, eqs. (1)-(3)/(5). A law fed
x_hat(k+1) computes the command for [t_{k+1}, t_{k+2}) exactly as an undelayed law
at sample k+1 would; only the prediction error remains.

Electrical part, eq. (1), exact zero-order-hold discretisation at a frozen
electrical speed w_e: with i = (i_d, i_q) and the voltage v = u(k-1) + f_hat,

    di/dt = A i + g,  A = [[-R_s/L_d, w_e L_q/L_d], [-w_e L_d/L_q, -R_s/L_q]],
                      g = [v_d/L_d, (v_q - w_e Phi)/L_q]
    i(k+1) = i_ss + e^(A Ts) (i(k) - i_ss),   i_ss = -A^-1 g             (P1)

Why exact and not forward Euler: at Ts = 1 ms the rotor turns n_p omega Ts = 0.42
rad (electrical) per period at 1000 r/min and R_s Ts/L = 0.28, and Euler's error is
then about 0.6 A on a 1-3 A increment (test_delay.py); the exact update has no such
error, costs a few transcendental calls (well under the law's own cost) and holds for
any L_d, L_q (det A = R_s^2/(L_d L_q) + w_e^2 > 0, so A^-1 exists).

Mechanical part, eq. (5) x1' = x2 + d1 with x2 = n_p Phi i_q / J, integrated with
the exact current integral of the same solution, int i dt = i_ss Ts + A^-1 (i(k+1) - i(k)):

    omega(k+1) = omega(k) + (n_p Phi / J) int_{t_k}^{t_k+1} i_q dt + Ts d1_hat     (P2)

d1_hat is the law's own disturbance estimate from the previous sample (the FTDO's
z1 for BNTSMC+FTDO, the NDO's for BC+NDO and NTSMC+DO: each lumps everything but
n_p Phi i_q / J, as eq. 5 does). A law without an observer (PI, BNTSMC) reports NaN;
the predictor then uses the nominal model's own part of d1, the friction -B omega/J
plus the reluctance torque n_p (L_d - L_q) i_d i_q / J of eq. (3) (zero for the
paper's surface machine); the unknown load then costs Ts T_L/J of prediction error
(0.19 rad/s for 0.5 N m at 1 ms).

Model-error correction (P3): the nominal model is wrong by the plant's parameter
errors, and at 1 ms that matters: a flux 30 % off leaves a back-EMF error of 24 V
at 600 r/min, i.e. Ts/L * 24 V = 7 A of prediction error per period, and with it
BNTSMC+FTDO settles 7 rad/s off the setpoint or runs away (measured). So the
predictor estimates the voltage f the nominal model misses from its own one-period
prediction error, as a first-order disturbance observer (1/Ts L per axis is the
sensitivity of i(k+1) to a held voltage for small Ts):

    f_hat <- f_hat + gamma (L / Ts) (i(k) - i_hat(k | k-1)),   gamma = 0.1       (P3)

f_hat then converges to the back-EMF and resistance error within ~1/gamma = 10
periods. The speed equation gets the same correction (P3'), d_hat <- d_hat + gamma
(omega(k) - omega_hat(k | k-1)) / Ts, added to d1 in (P2): without it a law with no
observer (PI, BNTSMC) predicts the acceleration a i_q that the unknown load cancels,
and the predicted speed runs Ts T_L / J ahead of the real one, a steady offset its
speed loop then regulates away on the wrong signal (1.3 rad/s = 12 r/min under
3.5 N m at 1 ms, measured with the PI cascade); with an observer it takes out what
is left of d1_hat's own error. gamma = 0.1 is the measured compromise (BNTSMC+FTDO, 1 ms, one period of
delay, plant L and Phi +/-30 %): with L 30 % low the i_q ripple is 0.001 A at
gamma = 0.1, 0.09 A at 0.2, 0.45 A at 0.3 and the loop is lost at 0.5 (a large
gamma follows the fast, voltage-proportional error of a wrong L); gamma = 0 keeps
the flux error (docs/control.md).

Mean speed (P4): omega moves by up to n_p Phi i_max Ts / J = 4.7 rad/s in one 1 ms
period at 10 A, which moves the back-EMF by 6 V and the predicted i_q by ~1 A if the
speed is frozen at omega(k). The electrical solution is therefore computed twice:
first at n_p omega(k), then at the period's mean speed omega(k) + Ts/2 (n_p Phi/J
(2 i_q(k) + i_q(k+1))/3 + d1) from the first pass (exact for a current ramp).

Reference: the law at the "virtual" sample k+1 should see x1*(t_{k+1}); the
shaped reference is advanced by its own Taylor series, w + Ts dw + Ts^2/2 ddw,
dw + Ts ddw (the shaper's ddw is continuous; the neglected Ts^3/6 x1*''' is below
4e-4 rad/s for a 600 r/min step with tau = 30 ms at 1 ms). Without this the
compensated loop would follow the reference one period late.

The applied command (``delay_compensation: auto``, ``AppliedDelay``): the predictor
above *assumes* that the command computed from sample k-1 is what the plant runs on
over [t_k, t_{k+1}). A drive that reports which command it applied (the feedback's
``applied``: the seq answered by the command that held over the period just
measured) replaces that assumption by what happened. At sample k the report gives
the lag L = (k - 1) - applied: 0 for a drive that applies a command in the period
it answers (no delay: lockstep, a fast drive), 1 for one period of delay, 2 where a
command missed its latch and the one before it held again (a doubled command).
``auto``:

- predicts only where the drive is delayed: L >= 1 in more than half of the last
  ``WINDOW`` reports (a miss adds one period to one report, so 5 % of misses move
  neither a delayed nor an undelayed drive's majority); with no report yet it does
  not predict (the former default, ``false``: a drive that never reports runs as
  before; set ``true`` for one known to apply each command a period late);
- where it predicts, it is the predictor above, the command in flight the law's
  last output: after a missed latch the newer command supersedes the late one at
  the next latch, so L = 2 never means that the next period runs late as well.
  (Dropping a missed period's prediction error from the learning (P3), so that the
  miss is not taken for a model error, was measured and is not done: with 5 % of
  latches missed on the delayed drive it raised the steady speed error RMS from
  0.066 to 0.076 rad/s, mean of 8 seeds of experiments/lockstep_drive.py; auto is
  therefore exactly the fixed predictor on a delayed drive, misses or not.)

A delay of more than one period is not predicted (L >= 2 counts as one period).

``predict`` is a pure scalar njit function: the simulator's compiled loop
(experiments/simulate.py) and ``Controller.step`` (control/base.py) call the same
code, so node and simulation predict identically.
"""
from __future__ import annotations

import math

import numpy as np

from pmsm_control._jit import njit
from pmsm_control.model.params import MotorParams

# parameter vector of ``predict``: the nominal model, Ts, correction gain
P_RS, P_LD, P_LQ, P_PHI, P_J, P_B, P_NP, P_TS, P_GAMMA = range(9)
# predictor state: the prediction of this sample's currents [A] and speed [rad/s]
# made one period ago (NaN: none yet), the estimated voltage error of the nominal
# model [V] and the estimated error of its speed equation [rad/s^2]
X_ID, X_IQ, X_FD, X_FQ, X_W, X_FW = range(6)
STATE_SIZE = 6
#: default gain of the model-error correction (P3)
GAMMA = 0.1


def pack_predictor(motor: MotorParams, Ts: float, gamma: float = GAMMA) -> np.ndarray:
    """Parameter vector of ``predict`` (nominal motor model, control period Ts)."""
    motor.validate('motor')
    return np.array([motor.R_s, motor.L_d, motor.L_q, motor.Phi, motor.J, motor.B,
                     float(motor.n_p), float(Ts), float(gamma)], dtype=np.float64)


def initial_state() -> np.ndarray:
    """Predictor state after a (re)start: no prediction yet, no model error known."""
    return np.array([math.nan, math.nan, 0.0, 0.0, math.nan, 0.0])


@njit
def _expm2(a11, a12, a21, a22, t):
    """e^(A t) of a real 2x2 matrix A in closed form (Cayley-Hamilton).

    With mu = tr(A)/2 and M = A - mu I, M^2 = d I, d = ((a11 - a22)/2)^2 + a12 a21:
    e^(A t) = e^(mu t) (c I + s M), c = cos(nu t), s = sin(nu t)/nu for d = -nu^2 < 0,
    cosh/sinh for d > 0 and c = 1, s = t for d = 0 (series near 0).
    """
    mu = 0.5 * (a11 + a22)
    h = 0.5 * (a11 - a22)
    d = h * h + a12 * a21
    z = d * t * t
    if abs(z) < 1e-8:                     # series: c = 1 + z/2, s = t (1 + z/6)
        c = 1.0 + 0.5 * z
        s = t * (1.0 + z / 6.0)
    elif d < 0.0:
        nu = math.sqrt(-d)
        c = math.cos(nu * t)
        s = math.sin(nu * t) / nu
    else:
        nu = math.sqrt(d)
        c = math.cosh(nu * t)
        s = math.sinh(nu * t) / nu
    e = math.exp(mu * t)
    return (e * (c + s * h), e * s * a12, e * s * a21, e * (c - s * h))


@njit
def _zoh(R, L_d, L_q, Phi, w_e, v_d, v_q, i_d, i_q, Ts):
    """(P1) over Ts at electrical speed w_e, voltage (v_d, v_q) held -> (i_d, i_q, int i_q dt)."""
    a11 = -R / L_d
    a12 = w_e * L_q / L_d
    a21 = -w_e * L_d / L_q
    a22 = -R / L_q
    g_d = v_d / L_d
    g_q = (v_q - w_e * Phi) / L_q
    det = a11 * a22 - a12 * a21                       # > 0 (R_s > 0)
    ss_d = -(a22 * g_d - a12 * g_q) / det             # i_ss = -A^-1 g
    ss_q = -(-a21 * g_d + a11 * g_q) / det
    e11, e12, e21, e22 = _expm2(a11, a12, a21, a22, Ts)
    dd0 = i_d - ss_d
    dq0 = i_q - ss_q
    i_d1 = ss_d + e11 * dd0 + e12 * dq0
    i_q1 = ss_q + e21 * dd0 + e22 * dq0
    # int i_q dt = i_ss,q Ts + [A^-1 (i(k+1) - i(k))]_q
    int_q = ss_q * Ts + (-a21 * (i_d1 - i_d) + a11 * (i_q1 - i_q)) / det
    return i_d1, i_q1, int_q


@njit
def predict(xd, pd, i_d, i_q, omega, w, dw, ddw, u_d, u_q, d1_hat):
    """One-period prediction (P1)-(P4) -> (i_d, i_q, omega, w, dw, ddw) at t_k + Ts.

    i_d, i_q, omega: the sample at t_k; (u_d, u_q): the command applied over
    [t_k, t_k + Ts) (the previous sample's); d1_hat: the law's estimate of d1
    [rad/s^2] or NaN (then the nominal friction and reluctance torque are used).
    xd (predictor state) is updated: model-error estimate and this prediction.
    """
    R = pd[P_RS]
    L_d = pd[P_LD]
    L_q = pd[P_LQ]
    Phi = pd[P_PHI]
    n_p = pd[P_NP]
    Ts = pd[P_TS]
    a = n_p * Phi / pd[P_J]                           # x2 = a i_q (eq. 5)
    if math.isnan(d1_hat):                            # no observer: the nominal part of d1
        d1 = (n_p * (L_d - L_q) * i_d * i_q - pd[P_B] * omega) / pd[P_J]
    else:
        d1 = d1_hat
    # (P3) model-error correction: the voltage error f of the nominal model that
    # explains last period's prediction error, low-pass filtered (gain gamma)
    if not math.isnan(xd[X_ID]):
        gamma = pd[P_GAMMA] / Ts
        xd[X_FD] += gamma * L_d * (i_d - xd[X_ID])
        xd[X_FQ] += gamma * L_q * (i_q - xd[X_IQ])
    if not math.isnan(xd[X_W]):                       # (P3') the speed equation's error
        xd[X_FW] += pd[P_GAMMA] / Ts * (omega - xd[X_W])
    d1 += xd[X_FW]
    v_d = u_d + xd[X_FD]
    v_q = u_q + xd[X_FQ]
    # (P4) first pass at the sampled speed, second at the period's mean speed
    i_d1, i_q1, int_q = _zoh(R, L_d, L_q, Phi, n_p * omega, v_d, v_q, i_d, i_q, Ts)
    omega_m = omega + 0.5 * Ts * (a * (2.0 * i_q + i_q1) / 3.0 + d1)
    i_d1, i_q1, int_q = _zoh(R, L_d, L_q, Phi, n_p * omega_m, v_d, v_q, i_d, i_q, Ts)
    xd[X_ID] = i_d1
    xd[X_IQ] = i_q1
    omega1 = omega + a * int_q + Ts * d1              # (P2)
    xd[X_W] = omega1
    return (i_d1, i_q1, omega1,
            w + Ts * dw + 0.5 * Ts * Ts * ddw, dw + Ts * ddw, ddw)


def holding_voltage(motor: MotorParams, i_d: float, i_q: float,
                    omega: float) -> tuple[float, float]:
    """The (u_d, u_q) that holds the currents constant at speed omega, eq. (1) at di/dt = 0.

    The predictor's assumption for the command in flight when a law (re)starts from a
    measured state (nothing else is known about it): the present state then predicts
    itself, so a warm start adds no kick.
    """
    w_e = motor.n_p * omega
    return (motor.R_s * i_d - w_e * motor.L_q * i_q,
            motor.R_s * i_q + w_e * (motor.L_d * i_d + motor.Phi))


#: reports the delay estimate of ``AppliedDelay`` looks back on
WINDOW = 32


class AppliedDelay:
    """``auto``: is the drive delayed (one period) or not, from the applied reports.

    ``report(lag)`` once per sample with L = (seq - 1) - applied (None: no report);
    ``delayed``: L >= 1 in more than half of the last ``WINDOW`` reports, False
    before any. ``misses`` counts reports with L >= 2 (a command applied twice).
    """

    def __init__(self, window: int = WINDOW):
        self.window = int(window)
        self._lags: list[int] = []
        self._late = 0               # reports in the window with L >= 1
        self.misses = 0              # reports with L >= 2 (a doubled command)
        self.reports = 0

    @property
    def delayed(self) -> bool:
        n = len(self._lags)
        return 2 * self._late > n

    def report(self, lag: int | None) -> None:
        if lag is None or lag < 0:
            return                   # no report (or one the drive cannot have made)
        self.reports += 1
        late = lag >= 1
        self._lags.append(late)
        self._late += late
        if len(self._lags) > self.window:
            self._late -= self._lags.pop(0)
        self.misses += lag >= 2

    def copy_from(self, other: 'AppliedDelay') -> None:
        """Take ``other``'s history (a law hand-over: the drive stays the same)."""
        self._lags = list(other._lags)
        self._late = other._late
        self.misses, self.reports = other.misses, other.reports


def offline_compensation(mode: bool | str, computation_delay: int) -> bool:
    """Whether a simulator with a fixed ``computation_delay`` runs the predictor: the
    mode itself, or for ``'auto'`` what the drive's reports would show there (every
    command applied ``computation_delay`` periods late, no misses): delay 1."""
    return bool(computation_delay) if mode == 'auto' else bool(mode)

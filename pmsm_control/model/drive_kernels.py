"""The real drive's kernels (profile and vectors: model/drive.py): what it measures,
what voltage its inverter really applies, and the torques the plant model lacks.

Two operations, shared by the offline loops (experiments/simulate.py, batch.py) and
motor_sim's inverter (model/inverter.py), so all three compute the same numbers:

``drive_sample(x, xq, q, k)``, once per sample k at t_k = k Ts: the measurement the
law gets, (i_d, i_q, omega, theta) as the drive sees them.
- position: encoder ``theta_m = Delta floor(theta / Delta)``, Delta = 2 pi / 4N (x4
  decoding; the count is kept through the plant's substeps, ``encoder_advance``); a
  resolver ``theta_m = q_r round((theta + sigma n) / q_r)``; or the true angle.
- speed, M/T method (Ohmae, Matsuda, Kamiyama, Tachikawa, "A microprocessor-controlled
  high-accuracy wide-range speed regulator for motor drives", IEEE Trans. Ind.
  Electron. 29(3), 1982): the counts between the last encoder edge before t_{k-1} and
  the last edge before t_k, divided by the time between those edges as a capture
  timer of clock f_c latched it. At constant speed the only error is the timer's:
  |omega_m - omega| < |omega| / (f_c D - 1), D the edge interval (>= Ts - Delta/|omega|).
  Without an edge in the window the estimate decays as Delta / (t_k - t_edge), the
  fastest speed that gives no edge. PLL: a type-2 tracking loop on theta_m,
  e = wrap(theta_m - theta^), I += k_i Ts e, omega_m = I + k_p e, theta^ += Ts omega_m
  (k_p = 2 zeta w_n, k_i = w_n^2).
- currents: the true (i_d, i_q, theta) at the sampling instant t_k - sample_advance
  into abc (amplitude-invariant transform, the package's dq scaling: |u_dq| is a
  phase's peak), two phase sensors i_x,m = ADC((1 + g_x) i_x + o_x + sigma n_x),
  i_c = -i_a - i_b, and back to dq at the *measured* electrical angle n_p theta_m.
  ADC: LSB round(x / LSB) clipped to [-range, range - LSB] (error <= LSB/2 in range).

``drive_pieces(x, p, xq, q, u_d, u_q, T_L, k, j0, j1, h, i_trip)``: PWM periods j0..j1-1
of period k with the command held. Per PWM period, at its start:
- the modulator realises the command at its own angle, the measured one extrapolated
  with the estimated speed, theta_mod = theta_m + omega_m (t - t_k): in the true dq
  frame the voltage is rotated by n_p (theta_mod - theta);
- DC link V(t) = V_dc (1 + r/2 sin(w_r t)); the modulator scales the command by
  V(t) / V_ref (V_ref the link voltage it sampled at t_k, or the nominal V_dc) and
  cannot exceed V(t)/sqrt(3);
- dead time and device drop: each pole voltage is off by -(t_d f_pwm V + V_drop)
  sgn(i_x) (Mohan, Undeland, Robbins, *Power Electronics*, 3rd ed., 2003, sec. 8.6.1),
  in abc by the sign of the true phase current (linear within +/-``current_band``),
  the common mode removed by the transform. Over an electrical period its mean is a
  dq vector of magnitude (4/pi)(t_d f_pwm V + V_drop) against the current (the
  fundamental of the six-step error wave; test_drive_inverter.py checks it).
Then the plant (``drive_rk4``: the RK4 of ``pmsm_step`` with the same substeps, plus
the cogging torque A1 sin(N theta) + A2 sin(2 N theta) and the friction
-T_c sat(omega / omega_s) - b omega in eq. (2)) advances over the PWM period; the
encoder's count and its last edge's time are updated after every substep.

Noise is counter-based: ``gauss(seed, k, channel)`` is a pure function of its
arguments (a 32-bit integer hash, Marsaglia's polar method), the same in every loop
and in Python.
"""
from __future__ import annotations

import math

from pmsm_control._jit import njit
from pmsm_control.model.drive import (
    P_ADVANCE, P_COG_A1, P_COG_A2, P_COG_N, P_COULOMB, P_CUR, P_DC_COMP, P_DELTA, P_DROP,
    P_DT_DV, P_GAIN_A, P_GAIN_B, P_IBAND, P_INV, P_LSB, P_MECH, P_MOD, P_MT_CLOCK, P_N_P,
    P_NOISE, P_OFF_A, P_OFF_B, P_PLL_KI, P_PLL_KP, P_POS, P_RANGE, P_RES_NOISE, P_RES_Q,
    P_RIPPLE, P_RIP_W, P_SEED, P_SPEED, P_TS, P_VDC, P_VISC, P_W_S, Q_CAP, Q_CAP_ID, Q_CAP_IQ,
    Q_CAP_TH, Q_COUNT, Q_EDGE, Q_EDGE_N, Q_EDGE_T, Q_M_T, Q_M_TH, Q_M_W, Q_PLL_I, Q_PLL_TH,
    Q_SC_C, Q_SC_S, Q_SC_TH, Q_TH, Q_VREF, Q_W_MT, Q_WIN, Q_WIN_N, Q_WIN_T)
from pmsm_control.model.pmsm import H_SUB, J, TWO_PI, _derivatives, limit_circle, limit_voltage

SQRT3 = math.sqrt(3.0)
M32 = 0xFFFFFFFF
# noise channels (each draw of gauss2 owns 64: its polar method's tries)
CH_I, CH_RES = 0, 64
#: |angle| below which cos and sin are their Taylor polynomials (to d^6 and d^7: error
#: below d^8 / 8! = 4e-10 at the bound)
SMALL_ANGLE = 0.25
POS_ENCODER, POS_RESOLVER = 1, 2
SPEED_MT, SPEED_PLL = 1, 2


# -- noise: a counter-based generator ---------------------------------------------------
@njit
def _mul32(a, b):
    """(a * b) mod 2^32 for a, b < 2^32, in products below 2^49 (exact in int64 and Python)."""
    return (a * (b & 0xFFFF) + (((a * (b >> 16)) & 0xFFFF) << 16)) & M32


@njit
def _fmix32(h):
    """MurmurHash3's 32-bit finaliser (an invertible avalanche of all 32 bits)."""
    h ^= h >> 16
    h = _mul32(h, 0x85EBCA6B)
    h ^= h >> 13
    h = _mul32(h, 0xC2B2AE35)
    h ^= h >> 16
    return h


@njit
def noise_base(seed, k):
    """The hash of (seed, sample k) every channel of that sample starts from."""
    return _fmix32(_fmix32((seed & M32) ^ 0x9E3779B9) ^ (k & M32))


@njit
def uniform_at(base, ch):
    """A uniform number in (0, 1) of channel ch of the sample whose ``noise_base`` is base."""
    return (_fmix32(base ^ _mul32(ch + 1, 0x27D4EB2F)) + 0.5) * 2.3283064365386963e-10


@njit
def uniform(seed, k, ch):
    """A uniform number in (0, 1), a pure function of (seed, sample k, channel)."""
    return uniform_at(noise_base(seed, k), ch)


@njit
def gauss2_at(base, ch):
    """Two independent standard normal numbers: Marsaglia's polar method on channels
    ch + 2 a, ch + 2 a + 1 (a = 0, 1, ... until a point falls inside the unit circle;
    ch .. ch + 63 are this draw's; after 32 misses, probability 1e-21, the last pair is
    taken as it is)."""
    for a in range(32):
        u = 2.0 * uniform_at(base, ch + 2 * a) - 1.0
        v = 2.0 * uniform_at(base, ch + 2 * a + 1) - 1.0
        r2 = u * u + v * v
        if 0.0 < r2 < 1.0:
            f = math.sqrt(-2.0 * math.log(r2) / r2)
            return u * f, v * f
    return 0.0, 0.0


@njit
def gauss2(seed, k, ch):
    """``gauss2_at`` of (seed, sample k)."""
    return gauss2_at(noise_base(seed, k), ch)


@njit
def gauss(seed, k, ch):
    """A standard normal number (the first of ``gauss2``)."""
    return gauss2(seed, k, ch)[0]


@njit
def small_cos_sin(d):
    """(cos d, sin d): Taylor polynomials for |d| < SMALL_ANGLE, else exact."""
    if abs(d) < SMALL_ANGLE:
        d2 = d * d
        return (1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0)),
                d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0))))
    return math.cos(d), math.sin(d)


@njit
def _rotated(c, s, d):
    """(cos, sin) of a + d from (cos a, sin a) = (c, s), d small (one step of a turning angle)."""
    cd, sd = small_cos_sin(d)
    return c * cd - s * sd, s * cd + c * sd


@njit
def cos_sin(xq, th):
    """(cos th, sin th), kept in xq for the next call: the same angle again costs
    nothing, an angle close to the last one a small rotation of it (the electrical
    angle moves by at most a few tenths of a radian per PWM period)."""
    d = th - xq[Q_SC_TH]
    if d != 0.0:
        if abs(d) < 0.1:            # error of a rotation < 0.1^8/8! = 2.5e-13: no drift to speak of
            c, s = _rotated(xq[Q_SC_C], xq[Q_SC_S], d)
        else:
            c, s = math.cos(th), math.sin(th)
        xq[Q_SC_TH] = th
        xq[Q_SC_C] = c
        xq[Q_SC_S] = s
    return xq[Q_SC_C], xq[Q_SC_S]


# -- encoder and mechanics inside the plant's substeps ----------------------------------
@njit
def encoder_advance(xq, q, th0, th1, t0, dt):
    """The angle moved from th0 at t0 to th1 at t0 + dt (linearly, within a substep):
    the count, and the capture timer's latch of the last edge crossed (the caller
    keeps the angle, xq[Q_TH])."""
    delta = q[P_DELTA]
    n1 = math.floor(th1 / delta)
    if n1 != xq[Q_COUNT]:
        b = n1 * delta if n1 > xq[Q_COUNT] else (n1 + 1.0) * delta   # the last boundary
        frac = (b - th0) / (th1 - th0) if th1 != th0 else 1.0
        frac = min(1.0, max(0.0, frac))
        f_c = q[P_MT_CLOCK]
        xq[Q_EDGE_T] = math.ceil((t0 + frac * dt) * f_c) / f_c      # latched at the next tick
        xq[Q_EDGE_N] = n1
        xq[Q_EDGE] = 1.0
        xq[Q_COUNT] = n1


@njit
def cogging(q, c, s):
    """Cogging torque [N m] with (c, s) = (cos, sin) of N theta:
    A1 sin(N theta) + A2 sin(2 N theta)."""
    return s * (q[P_COG_A1] + 2.0 * q[P_COG_A2] * c)


@njit
def friction(q, omega, inv_ws):
    """Friction torque [N m] beyond the motor file's B omega: -T_c sat(omega / omega_s)
    - b omega (inv_ws = 1 / omega_s)."""
    x = omega * inv_ws
    sat = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
    return -q[P_COULOMB] * sat - q[P_VISC] * omega


@njit
def mech_torque(q, omega, c, s):
    """Cogging and friction [N m] on the rotor, beyond the motor file's B omega."""
    return cogging(q, c, s) + friction(q, omega, 1.0 / q[P_W_S])



@njit
def _substeps(p, q, xq, a, b, c, th, cc, cs, cnt, edge, u_d, u_q, T_L, n, dt, t0):
    """n RK4 substeps of dt from t0 (``pmsm_step``'s arithmetic, the drive's mechanics in
    eq. 2) on the state in locals: returns (a, b, c, th, cc, cs, cnt, edge). (cc, cs):
    cos, sin of the cogging phase N theta, carried by small rotations; cnt: the encoder
    count; edge: (th0, th1, t0, dt, count before) of the last substep whose count
    changed (th0 = NaN: none yet), from which ``_latch`` times the last edge. The
    cogging torque of a substep is the one at its midpoint angle theta + omega dt/2
    (the phase N theta moves by at most 0.2 rad per 25 us substep at 1000 r/min and
    order 72): one evaluation per substep, not four."""
    mech = q[P_MECH] != 0.0
    cog = q[P_COG_A1] != 0.0 or q[P_COG_A2] != 0.0
    enc = q[P_POS] == POS_ENCODER
    inv_j = 1.0 / p[J]
    inv_ws = 1.0 / q[P_W_S]
    delta = q[P_DELTA]
    N = q[P_COG_N]
    t_cog = 0.0
    for s in range(n):
        if cog:
            mc, ms = _rotated(cc, cs, N * 0.5 * dt * c)        # at the substep's midpoint
            t_cog = cogging(q, mc, ms)
        k1a, k1b, k1c, k1t = _derivatives(p, a, b, c, u_d, u_q, T_L)
        if mech:
            k1c += (t_cog + friction(q, c, inv_ws)) * inv_j
        a2, b2, c2 = a + 0.5 * dt * k1a, b + 0.5 * dt * k1b, c + 0.5 * dt * k1c
        k2a, k2b, k2c, k2t = _derivatives(p, a2, b2, c2, u_d, u_q, T_L)
        if mech:
            k2c += (t_cog + friction(q, c2, inv_ws)) * inv_j
        a3, b3, c3 = a + 0.5 * dt * k2a, b + 0.5 * dt * k2b, c + 0.5 * dt * k2c
        k3a, k3b, k3c, k3t = _derivatives(p, a3, b3, c3, u_d, u_q, T_L)
        if mech:
            k3c += (t_cog + friction(q, c3, inv_ws)) * inv_j
        a4, b4, c4 = a + dt * k3a, b + dt * k3b, c + dt * k3c
        k4a, k4b, k4c, k4t = _derivatives(p, a4, b4, c4, u_d, u_q, T_L)
        if mech:
            k4c += (t_cog + friction(q, c4, inv_ws)) * inv_j
        a += dt / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        b += dt / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
        c += dt / 6.0 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
        th1 = th + dt / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
        if enc:
            n1 = float(math.floor(th1 / delta))      # as encoder_advance counts
            if n1 != cnt:
                edge = (th, th1, t0 + s * dt, dt, cnt)
                cnt = n1
        if cog:
            cc, cs = _rotated(cc, cs, N * (th1 - th))
        th = th1
    return a, b, c, th, cc, cs, cnt, edge


@njit
def _latch(xq, q, cnt, edge):
    """The encoder's state after substeps: its count and the capture timer's latch of
    the last edge crossed (``encoder_advance`` of the last substep that crossed one)."""
    th0, th1, t0, dt, before = edge
    if th0 == th0:                         # not NaN: an edge was crossed
        xq[Q_COUNT] = before
        encoder_advance(xq, q, th0, th1, t0, dt)
    xq[Q_COUNT] = cnt


NO_EDGE = (math.nan, 0.0, 0.0, 0.0, 0.0)


@njit
def drive_rk4(x, p, xq, q, u_d, u_q, T_L, h, t0):
    """``pmsm_step``'s RK4 over h (voltage already applied: no limit here) with the
    drive's mechanics (``_substeps``), the unwrapped angle in xq and the encoder; x[3]
    gets the wrapped angle."""
    n = int(math.ceil(h / p[H_SUB] - 1e-9))
    if n < 1:
        n = 1
    th = xq[Q_TH]
    N = q[P_COG_N]
    a, b, c, th, cc, cs, cnt, edge = _substeps(p, q, xq, x[0], x[1], x[2], th,
                                               math.cos(N * th), math.sin(N * th),
                                               xq[Q_COUNT], NO_EDGE, u_d, u_q, T_L, n, h / n,
                                               t0)
    _store(x, xq, a, b, c, th)
    if q[P_POS] == POS_ENCODER:
        _latch(xq, q, cnt, edge)


@njit
def _store(x, xq, a, b, c, th):
    x[0] = a
    x[1] = b
    x[2] = c
    xq[Q_TH] = th
    w = th - TWO_PI * math.floor(th / TWO_PI)
    x[3] = 0.0 if w >= TWO_PI else w


# -- the inverter ----------------------------------------------------------------------
@njit
def link_voltage(q, t):
    """DC-link voltage at t [V]: V_dc (1 + r/2 sin(w_r t))."""
    if q[P_RIPPLE] == 0.0:
        return q[P_VDC]
    return q[P_VDC] * (1.0 + 0.5 * q[P_RIPPLE] * math.sin(q[P_RIP_W] * t))


@njit
def _sgn_band(i, band):
    if band > 0.0 and abs(i) < band:
        return i / band
    return 1.0 if i > 0.0 else (-1.0 if i < 0.0 else 0.0)


@njit
def voltage_error(q, i_d, i_q, co, si, v_link):
    """Dead time and device drop as a dq voltage error [V] at the electrical angle whose
    (cos, sin) is (co, si)."""
    dv = q[P_DT_DV] * v_link + q[P_DROP]
    i_al = i_d * co - i_q * si
    i_be = i_d * si + i_q * co
    band = q[P_IBAND]
    s_a = _sgn_band(i_al, band)
    s_b = _sgn_band(-0.5 * i_al + 0.5 * SQRT3 * i_be, band)
    s_c = _sgn_band(-0.5 * i_al - 0.5 * SQRT3 * i_be, band)
    e_al = -dv * (2.0 * s_a - s_b - s_c) / 3.0          # pole errors, common mode removed
    e_be = -dv * (s_b - s_c) / SQRT3
    return e_al * co + e_be * si, -e_al * si + e_be * co


@njit
def applied_voltage(xq, q, i_d, i_q, th, u_d, u_q, t):
    """The dq voltage the power stage applies over the PWM period starting at t for the
    (already limited) command (u_d, u_q), the machine at currents (i_d, i_q) and
    angle th: modulator angle, DC link, dead time."""
    n_p = q[P_N_P]
    v_link = link_voltage(q, t)
    v_d, v_q = u_d, u_q
    if q[P_RIPPLE] != 0.0:
        k = v_link / xq[Q_VREF]
        v_d, v_q = limit_circle(v_d * k, v_q * k, v_link / SQRT3)
    if q[P_MOD] != 0.0:
        d = n_p * (xq[Q_M_TH] + xq[Q_M_W] * (t - xq[Q_M_T]) - th)
        co, si = small_cos_sin(d)
        v_d, v_q = co * v_d - si * v_q, si * v_d + co * v_q
    if q[P_INV] != 0.0:
        co, si = cos_sin(xq, n_p * th)
        e_d, e_q = voltage_error(q, i_d, i_q, co, si, v_link)
        v_d += e_d
        v_q += e_q
    return v_d, v_q


@njit
def _capture(xq, i_d, i_q, th):
    xq[Q_CAP_ID] = i_d
    xq[Q_CAP_IQ] = i_q
    xq[Q_CAP_TH] = th
    xq[Q_CAP] = 1.0


@njit
def drive_pieces(x, p, xq, q, u_d, u_q, T_L, k, j0, j1, h, i_trip):
    """PWM periods j0..j1-1 (each h s) of control period k on one held command:
    (next period, tripped, command after the inverter's circle). Stops after a
    period that ends with |i_dq| > i_trip (pass inf for no trip). The state stays in
    locals over all the periods of the call (written back at its end)."""
    u_d, u_q = limit_voltage(p, u_d, u_q)
    Ts = q[P_TS]
    t_k = k * Ts
    adv = q[P_ADVANCE]
    t_cap = t_k + Ts - adv
    h_sub = p[H_SUB]
    n = int(math.ceil(h / h_sub - 1e-9))
    if n < 1:
        n = 1
    a, b, c, th = x[0], x[1], x[2], xq[Q_TH]
    N = q[P_COG_N]
    cc, cs = 1.0, 0.0
    if q[P_COG_A1] != 0.0 or q[P_COG_A2] != 0.0:
        cc, cs = math.cos(N * th), math.sin(N * th)
    cnt, edge = xq[Q_COUNT], NO_EDGE
    tripped = False
    j_end = j1
    for j in range(j0, j1):
        t0 = t_k + j * h
        v_d, v_q = applied_voltage(xq, q, a, b, th, u_d, u_q, t0)
        if adv > 0.0 and t0 < t_cap <= t0 + h * (1.0 + 1e-9):
            h1 = t_cap - t0                     # the sampling instant is inside this period
            if h1 > 0.0:
                m = max(1, int(math.ceil(h1 / h_sub - 1e-9)))
                a, b, c, th, cc, cs, cnt, edge = _substeps(p, q, xq, a, b, c, th, cc, cs, cnt,
                                                           edge, v_d, v_q, T_L, m, h1 / m, t0)
            _capture(xq, a, b, th)
            h2 = h - h1
            if h2 > 1e-12 * h:
                m = max(1, int(math.ceil(h2 / h_sub - 1e-9)))
                a, b, c, th, cc, cs, cnt, edge = _substeps(p, q, xq, a, b, c, th, cc, cs, cnt,
                                                           edge, v_d, v_q, T_L, m, h2 / m,
                                                           t_cap)
        else:
            a, b, c, th, cc, cs, cnt, edge = _substeps(p, q, xq, a, b, c, th, cc, cs, cnt,
                                                       edge, v_d, v_q, T_L, n, h / n, t0)
        if math.sqrt(a * a + b * b) > i_trip:
            tripped = True
            j_end = j + 1
            break
    _store(x, xq, a, b, c, th)
    if q[P_POS] == POS_ENCODER:
        _latch(xq, q, cnt, edge)
    return j_end, tripped, u_d, u_q


@njit
def drive_coast_angle(x, xq, q, th_before, t0, h):
    """After a gates-off step (inverter.coast_step moved x[3]): the unwrapped angle and
    the encoder follow the wrapped angle's change."""
    d = x[3] - th_before
    d -= TWO_PI * math.floor(d / TWO_PI + 0.5)        # the short way round
    th1 = xq[Q_TH] + d
    if q[P_POS] == POS_ENCODER:
        encoder_advance(xq, q, xq[Q_TH], th1, t0, h)
    xq[Q_TH] = th1
    if q[P_ADVANCE] > 0.0:
        _capture(xq, x[0], x[1], th1)


# -- the measurement -----------------------------------------------------------------------
@njit
def _adc(x, lsb, rng):
    if lsb > 0.0:
        x = lsb * math.floor(x / lsb + 0.5)
        if x > rng - lsb:
            x = rng - lsb
        elif x < -rng:
            x = -rng
    return x


@njit
def sense_currents(xq, q, i_d, i_q, th_e, th_e_m, seed, k):
    """(i_d, i_q) as the drive measures them (module docstring)."""
    co, si = cos_sin(xq, th_e)
    i_a = i_d * co - i_q * si
    i_b = (-0.5 * co + 0.5 * SQRT3 * si) * i_d + (0.5 * si + 0.5 * SQRT3 * co) * i_q
    sigma = q[P_NOISE]
    n_a, n_b = 0.0, 0.0
    if sigma > 0.0:
        n_a, n_b = gauss2(seed, k, CH_I)                # both phases from one draw
        n_a *= sigma
        n_b *= sigma
    m_a = _adc((1.0 + q[P_GAIN_A]) * i_a + q[P_OFF_A] + n_a, q[P_LSB], q[P_RANGE])
    m_b = _adc((1.0 + q[P_GAIN_B]) * i_b + q[P_OFF_B] + n_b, q[P_LSB], q[P_RANGE])
    i_al = m_a                                   # Clarke with i_c = -i_a - i_b
    i_be = (m_a + 2.0 * m_b) / SQRT3
    co, si = _rotated(co, si, th_e_m - th_e)    # the measured angle is close to the true one
    return i_al * co + i_be * si, -i_al * si + i_be * co


@njit
def estimate_mt(xq, q, t_k):
    """The M/T speed at t_k from the encoder's edges (module docstring)."""
    w = xq[Q_W_MT]
    if xq[Q_EDGE] != 0.0:
        if xq[Q_WIN] != 0.0 and xq[Q_EDGE_N] != xq[Q_WIN_N]:
            dt = xq[Q_EDGE_T] - xq[Q_WIN_T]
            if dt > 0.0:
                w = (xq[Q_EDGE_N] - xq[Q_WIN_N]) * q[P_DELTA] / dt
        elif xq[Q_WIN] != 0.0:                   # no edge since the last sample
            bound = q[P_DELTA] / max(t_k - xq[Q_EDGE_T], 1e-300)
            if abs(w) > bound:
                w = math.copysign(bound, w)
        xq[Q_WIN] = 1.0
        xq[Q_WIN_N] = xq[Q_EDGE_N]
        xq[Q_WIN_T] = xq[Q_EDGE_T]
    xq[Q_W_MT] = w
    return w


@njit
def estimate_pll(xq, q, th_m):
    """One step of the type-2 tracking loop on the measured angle (module docstring)."""
    Ts = q[P_TS]
    e = th_m - xq[Q_PLL_TH]
    e -= TWO_PI * math.floor(e / TWO_PI + 0.5)      # wrapped to [-pi, pi)
    w = xq[Q_PLL_I] + q[P_PLL_KP] * e
    xq[Q_PLL_I] += q[P_PLL_KI] * Ts * e
    xq[Q_PLL_TH] += Ts * w                          # predicted angle at the next sample
    return w


@njit
def drive_sample(x, xq, q, k):
    """The measurement at sample k (i_d, i_q, omega, theta in [0, 2 pi)) and the
    modulator's angle and speed for the next period (module docstring)."""
    seed = int(q[P_SEED])
    t_k = k * q[P_TS]
    th = xq[Q_TH]
    pos = q[P_POS]
    if pos == POS_ENCODER:
        th_m = q[P_DELTA] * xq[Q_COUNT]
    elif pos == POS_RESOLVER:
        qr = q[P_RES_Q]
        n = q[P_RES_NOISE] * gauss(seed, k, CH_RES) if q[P_RES_NOISE] > 0.0 else 0.0
        th_m = qr * math.floor((th + n) / qr + 0.5)
    else:
        th_m = th
    spd = q[P_SPEED]
    if spd == SPEED_MT:
        w_m = estimate_mt(xq, q, t_k)
    elif spd == SPEED_PLL:
        w_m = estimate_pll(xq, q, th_m)
    else:
        w_m = x[2]
    if q[P_CUR] != 0.0:
        n_p = q[P_N_P]
        if q[P_ADVANCE] > 0.0:
            i_d, i_q, th_i = xq[Q_CAP_ID], xq[Q_CAP_IQ], xq[Q_CAP_TH]
        else:
            i_d, i_q, th_i = x[0], x[1], th
        i_d, i_q = sense_currents(xq, q, i_d, i_q, n_p * th_i, n_p * th_m, seed, k)
    else:
        i_d, i_q = x[0], x[1]
    xq[Q_M_TH] = th_m
    xq[Q_M_W] = w_m
    xq[Q_M_T] = t_k
    if q[P_DC_COMP] != 0.0:
        xq[Q_VREF] = link_voltage(q, t_k)
    else:
        xq[Q_VREF] = q[P_VDC]
    th_w = th_m - TWO_PI * math.floor(th_m / TWO_PI)
    if th_w >= TWO_PI:
        th_w = 0.0
    return i_d, i_q, w_m, th_w

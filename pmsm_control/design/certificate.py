"""Stability certificate: the linearised *sampled* closed loop over a box of plant errors.

The closed loop of one control period is the map z(k+1) = F(z(k)) of the offline
simulator's loop (experiments/simulate.py), written here over a flat state

    z = [i_d, i_q, omega | x_c | x_d, u_held, d1_prior | u_delayed]

with the plant advanced by its own ZOH step (``pmsm_step``, eqs. 1-4, the *true*
motor), the law's own compiled kernel (the *nominal* motor), the one-step
predictor of control/delay.py where delay compensation is on, and the command in
flight where the drive has one period of computation delay. theta does not enter
the dq dynamics and the reference is held constant (the shaper is a stable filter
outside the loop), so neither is a state. Counters and limit flags of a
multi-rate law (``Controller.discrete_states``) are not perturbed, and the map is
taken over one schedule cycle (``samples_per_cycle`` periods: the PI cascade's
speed loop runs every N-th period), so the certificate is that of the monodromy map.

Linearisation: central differences of F at an equilibrium z* (Newton's method on
F(z) = z from the law's own bumpless warm start), with the current and voltage
limits of controller and inverter lifted (``UNLIMITED``): inactive at an operating
point inside them, and without them there is no second, saturated fixed point to
find; an equilibrium that would need more current or voltage than the drive has
makes the operating point infeasible (rho = inf, not certified). The sliding-mode laws and the
FTDO contain signed fractional powers and sgn() (eqs. 8, 12, 15, 16, 20 and the
NTSM surface), which have no derivative at zero (or a zero one). The map is
therefore that of each law's *linear twin* (``linear_twin``): the same compiled
kernel with every power |e|^a sgn(e) replaced by its describing-function gain
N_a(A) e at the design amplitude A of rules R5 (design/rules.py),

    N_a(A) = (2 / sqrt(pi)) Gamma(a/2 + 1) / Gamma(a/2 + 3/2) A^(a - 1),

the gain of the first harmonic of a sinusoid of amplitude A through the power (N_1 = 1,
N_0 = 4/(pi A) for a relay); the reaching laws' switching terms k1 sgn(s1), k3 sgn(s2)
are left out (bounded inputs of at most U_sw, 0.1 % of the voltage range, whose effect is
chattering, not stability). Amplitudes: BNTSMC's e2 at K a_i and e3 at a_i; the NTSM
surface's e1 at a_w; the FTDO's d1 error at a tenth of the design step D, its speed
error where its first injection carries that (l0 A0^(2/3) = D/10), its relay's input at
the second injection's output, l1 (D/10)^(1/2). The smooth laws (PI, BC+NDO) are their
own twins. The twin has the same equilibria as the law (every power is zero there).

The certificate: the spectral radius rho of dF (per period: the cycle's radius to
the power 1/N) is below 1 at every operating point and every plant of the box:
R_s, L (L_d and L_q together) and Phi each x0.7 and x1.3, J x0.5 and x2 (the 16
corners) and the nominal plant. ``margin`` = 1 - max rho. ``box_scale`` reports how
far the box can grow before rho reaches 1 (1.0 = exactly the box; 1.5 = errors of
+/-45 % and J x2^1.5 still certified).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from pmsm_control.control.base import Controller, Measurement
from pmsm_control.control import delay as predictor
from pmsm_control.control.delay import holding_voltage, predict
from pmsm_control.control.registry import make_controller
from pmsm_control.model.params import DriveLimits, MotorParams
from pmsm_control.model.pmsm import pack_plant, pmsm_step

#: the box of plant errors: factor pairs per MotorParams field (L scales L_d and L_q)
BOX = {'R_s': (0.7, 1.3), 'L': (0.7, 1.3), 'Phi': (0.7, 1.3), 'J': (0.5, 2.0)}


def box_plants(scale: float = 1.0) -> list[dict[str, float]]:
    """The nominal plant ({}) and the 16 corners of BOX, the box grown by ``scale``.

    Relative errors grow linearly (0.7 -> 1 - 0.3 scale) and J's factors in log
    space (2 -> 2^scale).
    """
    def grow(lo: float, hi: float) -> tuple[float, float]:
        if lo * hi == 1.0:                                    # J: x0.5 .. x2
            return lo ** scale, hi ** scale
        return max(1.0 - (1.0 - lo) * scale, 0.05), 1.0 + (hi - 1.0) * scale
    axes = [[(k, f) for f in grow(*v)] for k, v in BOX.items()]
    return [{}] + [dict(c) for c in itertools.product(*axes)]


@dataclass(frozen=True)
class OperatingPoint:
    """Where the loop is linearised: speed [rad/s] and load torque [N m]."""

    omega: float
    T_L: float


def operating_points(motor: MotorParams, limits: DriveLimits) -> list[OperatingPoint]:
    """Low and high speed (0.1 and 0.8 of the speed where the back-EMF reaches 0.8
    u_max), each at a light (5 %) and a heavy (50 %) fraction of the peak torque."""
    omega_b = 0.8 * limits.u_max / (motor.n_p * motor.Phi)
    T_pk = motor.K_t * limits.i_max
    return [OperatingPoint(f_w * omega_b, f_t * T_pk) for f_w in (0.1, 0.8) for f_t in (0.05, 0.5)]


class ClosedLoopMap:
    """One period of the simulator's loop as a map on a flat state vector (module docstring)."""

    def __init__(self, controller: Controller, plant: MotorParams, limits: DriveLimits,
                 delay: int, op: OperatingPoint):
        self.c = controller
        self.kernel = type(controller).kernel
        self.pp = pack_plant(plant, limits)
        self.plant = plant
        self.delay = int(delay)
        self.comp = predictor.offline_compensation(controller.delay_compensation, self.delay)
        self.obs = bool(controller.has_observer)
        self.op = op
        self.Ts = controller.Ts
        nc = controller.state_size
        self.o_c = 3
        self.o_d = 3 + nc
        self.nd = predictor.STATE_SIZE
        n = self.o_d + ((self.nd + 2 + self.obs) if self.comp else 0) + (2 if self.delay else 0)
        self.n = n
        skip = {self.o_c + i for i in controller.discrete_states}
        #: indices of the states that are linearised (not counters or flags)
        self.continuous = np.array([i for i in range(n) if i not in skip])

    def step(self, z: np.ndarray) -> np.ndarray:
        """z(k) -> z(k+1), exactly the operations of the simulator's loop body."""
        c = self.c
        z = z.copy()
        xp = np.array([z[0], z[1], z[2], 0.0])
        nc = c.state_size
        xc = z[self.o_c:self.o_c + nc].copy()
        w, dw, ddw = self.op.omega, 0.0, 0.0
        i_d, i_q, omega = xp[0], xp[1], xp[2]
        o = self.o_d
        if self.comp:
            nd = self.nd
            xd = z[o:o + nd].copy()
            d1p = z[o + nd + 2] if self.obs else math.nan
            i_d, i_q, omega, w, dw, ddw = predict(xd, c.pd, i_d, i_q, omega, w, dw, ddw,
                                                  z[o + nd], z[o + nd + 1], d1p)
        u_d, u_q, d1_hat = self.kernel(xc, c.p, i_d, i_q, omega, w, dw, ddw)
        if self.delay:
            pmsm_step(xp, self.pp, z[-2], z[-1], self.op.T_L, self.Ts)
            z[-2], z[-1] = u_d, u_q
        else:
            pmsm_step(xp, self.pp, u_d, u_q, self.op.T_L, self.Ts)
        z[0:3] = xp[0:3]
        z[self.o_c:self.o_c + nc] = xc
        if self.comp:
            nd = self.nd
            z[o:o + nd] = xd
            z[o + nd], z[o + nd + 1] = u_d, u_q
            if self.obs:
                z[o + nd + 2] = d1_hat
        return z

    def run(self, z: np.ndarray, n: int) -> np.ndarray:
        """n periods of ``step``."""
        for _ in range(n):
            z = self.step(z)
        return z

    def warm_start(self) -> np.ndarray:
        """The plant at its steady state for the operating point and the law's bumpless
        start from it (Controller.reset(meas)): the first guess of the equilibrium."""
        m, op = self.plant, self.op
        i_q = (op.T_L + m.B * op.omega) / (m.n_p * m.Phi)
        self.c.reset(Measurement(0.0, i_q, op.omega))
        z = np.zeros(self.n)
        z[0:3] = (0.0, i_q, op.omega)
        z[self.o_c:self.o_d] = self.c.x
        o = self.o_d
        if self.comp:
            nd = self.nd
            xd = predictor.initial_state()
            xd[predictor.X_ID], xd[predictor.X_IQ], xd[predictor.X_W] = 0.0, i_q, op.omega
            z[o:o + nd] = xd
            z[o + nd:o + nd + 2] = holding_voltage(self.c.motor, 0.0, i_q, op.omega)
            if self.obs:
                z[o + nd + 2] = -self.c.motor.n_p * self.c.motor.Phi * i_q / self.c.motor.J
        if self.delay:
            z[-2:] = holding_voltage(m, 0.0, i_q, op.omega)
        return z

    def jacobian(self, z: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Central differences of the cycle map at z with steps delta (continuous states)."""
        N = self.c.samples_per_cycle
        idx = self.continuous
        J = np.empty((len(idx), len(idx)))
        for col, j in enumerate(idx):
            zp = z.copy()
            zm = z.copy()
            zp[j] += delta[j]
            zm[j] -= delta[j]
            J[:, col] = (self.run(zp, N)[idx] - self.run(zm, N)[idx]) / (2.0 * delta[j])
        return J

    def equilibrium(self, delta: np.ndarray, iterations: int = 20) -> np.ndarray:
        """The fixed point of F^N (N: samples_per_cycle) near the law's warm start:
        Newton's method with a backtracking line search, residuals in units of
        ``delta``. (The map is smooth: the linear twin without limits.)"""
        N = self.c.samples_per_cycle
        idx = self.continuous
        scale = delta[idx]

        def residual(z):
            r = (self.run(z, N) - z)[idx]
            return r, float(np.max(np.abs(r / scale))) if np.all(np.isfinite(r)) else math.inf

        z = self.warm_start()
        r, size = residual(z)
        for _ in range(iterations):
            if size < 1e-6 or not math.isfinite(size):
                break
            A = self.jacobian(z, delta) - np.eye(len(idx))
            try:
                step = np.linalg.lstsq(A, -r, rcond=None)[0]
            except np.linalg.LinAlgError:
                break
            if not np.all(np.isfinite(step)):
                break
            for _ in range(10):
                trial = z.copy()
                trial[idx] += step
                r_t, size_t = residual(trial)
                if size_t < size:
                    z, r, size = trial, r_t, size_t
                    break
                step *= 0.5
            else:
                break
        return z


def describing_gain(a: float, A: float) -> float:
    """N_a(A): first-harmonic gain of e -> |e|^a sgn(e) at amplitude A (module docstring)."""
    return 2.0 / math.sqrt(math.pi) * math.gamma(a / 2 + 1) / math.gamma(a / 2 + 1.5) * A ** (a - 1)


def linear_twin(controller: Controller, b) -> np.ndarray:
    """The parameter vector of ``controller``'s linear twin at the amplitudes of ``b``
    (design.rules.Bandwidths): every power by its describing-function gain, exponents 1,
    the switching terms of the reaching laws off (module docstring)."""
    from pmsm_control.control import bntsmc as B
    from pmsm_control.control import bntsmc_ftdo as BF
    from pmsm_control.control import ntsmc_do as N

    p = controller.p.copy()
    if controller.name in ('bntsmc', 'bntsmc_ftdo'):
        K = p[B.N_P] * p[B.PHI] / p[B.J]
        p[B.BETA1] *= describing_gain(p[B.A1], K * b.a_i)
        p[B.BETA2] *= describing_gain(p[B.A2], b.a_i)
        p[B.A1] = p[B.A2] = 1.0
        p[B.K1] = p[B.K3] = 0.0
    if controller.name == 'bntsmc_ftdo':
        A1 = 0.1 * b.D
        A0 = (A1 / p[BF.L0]) ** (1.0 / p[BF.E0])
        A2 = p[BF.LL1] * A1 ** p[BF.E1]
        p[BF.L0] *= describing_gain(p[BF.E0], A0)
        p[BF.LL1] *= describing_gain(p[BF.E1], A1)
        p[BF.LL2] *= describing_gain(0.0, A2)
        p[BF.E0] = p[BF.E1] = 1.0
    if controller.name == 'ntsmc_do':
        n_s = describing_gain(p[N._ALPHA], b.a_w)       # surface: e1^(p/q) / beta
        n_l = describing_gain(p[N._ALPHA2], b.a_w)      # law: beta (q/p) e1^(2 - p/q)
        beta = p[N._BETA]
        p[N._BETA] = beta / n_s
        p[N._QP] *= beta * n_l / p[N._BETA]
        p[N._ALPHA] = p[N._ALPHA2] = 1.0
        if p[N._PHI] == 0.0:                            # sgn(s): a switching term, left out
            p[N._ETA] = 0.0
    return p


#: limits of the linearised loop: far beyond any operating point (module docstring)
UNLIMITED = DriveLimits(V_dc=1e9, i_max=1e9, i_trip=2e9)


def spectral_radius(law: str, gains, nominal: MotorParams, limits: DriveLimits, Ts: float,
                    delay: int, compensation: bool, op: OperatingPoint,
                    plant: dict[str, float] | None = None) -> float:
    """rho of the linearised sampled loop (per period) for one plant and operating point.

    The twin runs without the current and voltage limits: at an operating point
    inside them they are inactive, so the local dynamics are the same, and without
    them the loop has no second, saturated fixed point (a loaded machine pulled
    against a limit with a frozen integrator) for the equilibrium search to find. An
    operating point whose equilibrium needs more than ``limits`` allow (current
    beyond i_max or a voltage beyond the circle) is infeasible: rho = inf.
    """
    from pmsm_control.design.rules import bandwidths

    true = nominal.scaled(**plant) if plant else nominal
    ctrl = make_controller(law, gains, nominal, UNLIMITED, Ts, compensation)
    ctrl.p[:] = linear_twin(ctrl, bandwidths(nominal, limits, Ts, delay, compensation=compensation))
    f = ClosedLoopMap(ctrl, true, UNLIMITED, delay, op)
    z = f.warm_start()
    delta = 1e-6 * np.maximum(np.abs(np.nan_to_num(z)), 1.0)
    z = f.equilibrium(delta)
    u = holding_voltage(true, z[0], z[1], z[2])
    if math.hypot(z[0], z[1]) > limits.i_max or math.hypot(*u) > limits.u_max:
        return math.inf
    delta = 1e-6 * np.maximum(np.abs(np.nan_to_num(z)), 1.0)
    J = f.jacobian(z, delta)
    if not np.all(np.isfinite(J)):
        return math.inf
    rho = float(np.max(np.abs(np.linalg.eigvals(J))))
    return rho ** (1.0 / ctrl.samples_per_cycle)


@dataclass
class Certificate:
    """rho per (plant, operating point); ``stable`` iff every rho < 1."""

    law: str
    Ts: float
    delay: int
    compensation: bool
    rho: dict[tuple[str, int], float] = field(default_factory=dict)   # (plant label, op index)
    points: list[OperatingPoint] = field(default_factory=list)

    @property
    def rho_max(self) -> float:
        return max(self.rho.values())

    @property
    def stable(self) -> bool:
        return self.rho_max < 1.0

    @property
    def margin(self) -> float:
        return 1.0 - self.rho_max

    @property
    def decay_rate(self) -> float:
        """-ln(rho_max) / Ts [1/s]: how fast the slowest mode of the worst case decays
        (< 0: grows), a figure that does not depend on the period as 1 - rho does."""
        return -math.log(self.rho_max) / self.Ts if self.rho_max > 0 else math.inf

    def worst(self) -> tuple[str, OperatingPoint, float]:
        (label, i), rho = max(self.rho.items(), key=lambda kv: kv[1])
        return label, self.points[i], rho


def plant_label(plant: dict[str, float]) -> str:
    return ','.join(f'{k}x{v:g}' for k, v in plant.items()) or 'nominal'


def certify(law: str, gains, motor: MotorParams, limits: DriveLimits, Ts: float,
            delay: int = 0, compensation: bool | None = None,
            plants: list[dict[str, float]] | None = None,
            points: list[OperatingPoint] | None = None) -> Certificate:
    """The certificate of ``law`` with ``gains`` over the box (module docstring).

    ``compensation`` defaults to ``delay == 1`` (the predictor is what the product
    runs on a drive with one period of delay).
    """
    comp = bool(delay) if compensation is None else bool(compensation)
    points = points or operating_points(motor, limits)
    plants = box_plants() if plants is None else plants
    cert = Certificate(law, Ts, delay, comp, points=points)
    for i, op in enumerate(points):
        for plant in plants:
            cert.rho[(plant_label(plant), i)] = spectral_radius(
                law, gains, motor, limits, Ts, delay, comp, op, plant)
    return cert


def box_scale(law: str, gains, motor: MotorParams, limits: DriveLimits, Ts: float,
              delay: int = 0, compensation: bool | None = None, upper: float = 3.0,
              iterations: int = 5, points: list[OperatingPoint] | None = None) -> float:
    """How far the box can grow with the certificate still holding (bisection).

    1.0 is the box itself (R_s, L, Phi +/-30 %, J x0.5..x2); 0.0 if even the box is not
    certified; ``upper`` if the certificate holds up to there.
    """
    def holds(scale: float) -> bool:
        return certify(law, gains, motor, limits, Ts, delay, compensation,
                       plants=box_plants(scale), points=points).stable

    if not holds(1.0):
        return 0.0
    if holds(upper):
        return upper
    lo, hi = 1.0, upper
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return lo

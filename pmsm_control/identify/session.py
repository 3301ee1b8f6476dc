"""The identification run: one drive sample in, one voltage command out (docs/identify.md).

``Session`` is a sampled loop like speed_controller's ``SpeedLoop`` (control/speed_loop.py):
the caller reads a ``DriveFeedback`` (a /drive/state message, or a simulated drive),
calls ``update`` and writes the returned ``DriveCommand``. No ROS import, no clock of
its own: time is the drive's sample count times Ts. The tests, in order (each only
when a requested parameter needs it, ``needed_tests``):

  enable  zero voltage with enable = 1 until the drive reports ENABLED
  probe   an open-loop voltage ramp along the stator phase axis nearest the rotor's
          d axis (it aligns the rotor there) until |i| = 0.35 i_max: a first R_s
          (slope of |u| over |i| on the ramp) and the bias voltage
  L_d     open-loop steps of that voltage around the bias (half periods 2..34
          samples): L_d from the first-order ARX fit (fits.fit_rl)
  R_s     four open-loop voltage levels for 0.2..0.8 i_max: R_s from the slope of
          u_d over i_d (fits.fit_resistance), the intercept u_e the inverter's error
  L_q     the bias for 0.5 i_max holding the rotor, open-loop q voltage steps of zero
          mean: the rotor rocks; L_q from an ARX(2,2) of i_q on u_q (fits.fit_l_io)
  accel   voltage to zero, dq current PIs (R_s, L_d, L_q; dead-time feedforward
          from u_e); i_q = 0.5 i_max from standstill to half the speed limit: the
          acceleration per ampere and a first flux, for the speed loop
  speeds  speed PI at 0.9, 0.6 and 0.3 of the speed limit with i_d = 0: Phi from the
          back EMF (fits.fit_flux), B and Coulomb friction from the torque
  J       torque steps +i and -i between 0.3 and 0.8 of the speed limit, twice:
          J from impulse over speed change (fits.fit_inertia)
  stop    speed PI down to standstill, currents to zero

Safe by construction: every current reference stays within 0.8 i_max and every speed
point within 0.9 of the speed limit; a measured |i_dq| above i_max, |omega| above the
speed limit, a voltage command beyond 0.95 of the circle u_dc/sqrt(3), a drive
fault, a drive that leaves ENABLED, a non-finite sample or stale state (``check_stale``)
aborts the run, and from then on every sample is answered with zero voltage and
enable = 0.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from pmsm_control.config_errors import ConfigError, check_number
from pmsm_control.control.sample_gate import SampleGate, finite
from pmsm_control.drive_interface import DriveCommand, DriveFeedback, DriveState, fault_names
from pmsm_control.identify import fits
from pmsm_control.identify.fits import Estimate, FitError

#: what can be identified (--params); n_p is given by the user
PARAMS = ('R_s', 'L_d', 'L_q', 'Phi', 'J', 'B')
TESTS = ('enable', 'probe', 'L_d', 'R_s', 'L_q', 'accel', 'speeds', 'J', 'stop')
#: the tests each parameter needs (its own and those whose results it uses)
NEEDS = {
    'L_d': ('probe', 'L_d'),
    'R_s': ('probe', 'L_d', 'R_s'),
    'L_q': ('probe', 'L_d', 'R_s', 'L_q'),
    'Phi': ('probe', 'L_d', 'R_s', 'accel', 'speeds', 'stop'),
    'B': ('probe', 'L_d', 'R_s', 'accel', 'speeds', 'stop'),
    'J': ('probe', 'L_d', 'R_s', 'accel', 'speeds', 'J', 'stop'),
}
#: current limit of the CAN protocol's i_d, i_q signals (config/pmsm_drive.dbc) [A]
MAX_CURRENT = 32.0

# fractions of the user's limits used by the tests
I_PROBE, I_STEP_D, I_LEVELS, I_BIAS_Q, I_STEP_Q, I_ACCEL = 0.35, 0.25, (0.2, 0.4, 0.6, 0.8), 0.5, 0.2, 0.5
W_ACCEL, W_POINTS, W_J = 0.5, (0.9, 0.6, 0.3), (0.3, 0.8)
W_RAMP = 0.1            # the speed ramps take 0.1 i_max of acceleration
I_REF_MAX = 0.8          # no current reference above 0.8 i_max
U_ABORT = 0.95           # a command beyond this share of u_dc/sqrt(3) aborts
HALVES_D = (2, 3, 5, 8, 13, 21, 34)


def parse_params(text: str) -> tuple[str, ...]:
    """--params: a comma-separated subset of PARAMS ('all': every one)."""
    names = [n.strip() for n in str(text).split(',') if n.strip()]
    if not names or names == ['all']:
        return PARAMS
    for n in names:
        if n == 'n_p':
            raise ConfigError('--params', 'n_p is given (--n-p), not identified: the drive '
                                          'reports the angle after its own n_p')
        if n not in PARAMS:
            raise ConfigError('--params', f'unknown parameter {n!r} (known: {", ".join(PARAMS)})')
    return tuple(p for p in PARAMS if p in names)


def needed_tests(params) -> tuple[str, ...]:
    need = {'enable'}
    for p in params:
        need.update(NEEDS[p])
    return tuple(t for t in TESTS if t in need)


@dataclass(frozen=True)
class IdentifyOptions:
    """What the user sets (SI): pole pairs, the limits every test stays inside."""

    n_p: int
    i_max: float                 # [A] no test current above 0.8 of this; |i_dq| above it aborts
    speed_max: float             # [rad/s] no speed point above 0.9 of this; above it aborts
    Ts: float = 1.0e-3           # [s] the drive's sample period
    params: tuple = PARAMS
    bandwidth: float = 0.0       # [rad/s] current loop; 0: 0.1/Ts
    i_trip: float = math.inf     # [A] the drive's trip level, when known (a motor file's)

    def validate(self) -> None:
        if isinstance(self.n_p, bool) or not isinstance(self.n_p, int) or self.n_p < 1:
            raise ConfigError('--n-p', f'must be a positive integer, got {self.n_p!r}')
        check_number('--i-max', self.i_max, minimum=0.0, strict=True)
        if self.i_max > MAX_CURRENT:
            raise ConfigError('--i-max', f'{self.i_max:g} A is beyond what the drive protocol '
                                         f'carries (+-{MAX_CURRENT:g} A)')
        if self.i_max >= self.i_trip:
            raise ConfigError('--i-max', f'{self.i_max:g} A is not below the drive\'s trip level '
                                         f'{self.i_trip:g} A: a test would trip it')
        check_number('--speed-max', self.speed_max, minimum=0.0, strict=True)
        if self.speed_max > 800.0:
            raise ConfigError('--speed-max', f'{self.speed_max:g} rad/s is beyond what the drive '
                                             'protocol carries (838 rad/s)')
        check_number('--period', self.Ts, minimum=0.0, maximum=0.1, strict=True)
        check_number('--bandwidth', self.bandwidth, minimum=0.0)
        if self.bandwidth * self.Ts > 0.5:
            raise ConfigError('--bandwidth', f'{self.bandwidth:g} rad/s is too fast for Ts = '
                                             f'{self.Ts:g} s (at most 0.5/Ts)')
        for p in self.params:
            if p not in PARAMS:
                raise ConfigError('--params', f'unknown parameter {p!r}')

    @property
    def omega_c(self) -> float:
        return self.bandwidth or 0.1 / self.Ts

    @property
    def tests(self) -> tuple[str, ...]:
        return needed_tests(self.params)


@dataclass(frozen=True)
class PlanStep:
    name: str
    what: str
    seconds: float          # expected simulated/drive time
    bound: bool = False     # True: an upper bound (the step ends on a speed)


def plan(o: IdentifyOptions) -> list[PlanStep]:
    """The run's steps with their currents, speeds and durations (--dry-run)."""
    i, w, Ts = o.i_max, o.speed_max, o.Ts
    d_cycle = 4 * sum(HALVES_D) * Ts
    steps = {
        'enable': PlanStep('enable', 'zero voltage, enable = 1, until the drive reports ENABLED',
                           0.05, True),
        'probe': PlanStep('probe', 'open-loop voltage ramp along the phase axis nearest the '
                                   f'rotor (aligns it) until |i| = {I_PROBE * i:.3g} A, then '
                                   '0.2 s held', 1.0, True),
        'L_d': PlanStep('L_d', f'd voltage steps +-R i of {I_STEP_D * i:.3g} A around '
                               f'{I_PROBE * i:.3g} A, half periods {HALVES_D[0]}..'
                               f'{HALVES_D[-1]} samples', d_cycle + 0.01),
        'R_s': PlanStep('R_s', 'i_d at ' + ', '.join(f'{f * i:.3g}' for f in I_LEVELS)
                        + ' A, open-loop voltage levels (settle >= 0.05 s, 0.2 s measured each)',
                        len(I_LEVELS) * 0.35, True),
        'L_q': PlanStep('L_q', f'i_d = {I_BIAS_Q * i:.3g} A holding the rotor, q voltage steps '
                               f'+-R i of {I_STEP_Q * i:.3g} A (zero mean: the rotor rocks)',
                        0.5, True),
        'accel': PlanStep('accel', f'voltage to zero, current loops on; i_q = {I_ACCEL * i:.3g} A '
                                   f'from standstill to {W_ACCEL * w:.4g} rad/s', 3.2, True),
        'speeds': PlanStep('speeds', 'speed held at ' + ', '.join(f'{f * w:.4g}' for f in W_POINTS)
                           + ' rad/s, i_d = 0 (0.4 s settle, 0.5 s measured each)',
                           len(W_POINTS) * 1.2, True),
        'J': PlanStep('J', f'i_q steps +-(0.1..{0.6 * i:.3g}) A between {W_J[0] * w:.4g} and '
                           f'{W_J[1] * w:.4g} rad/s, twice', 2.0, True),
        'stop': PlanStep('stop', 'speed to 0, currents to 0, enable = 0', 1.0, True),
    }
    return [steps[t] for t in o.tests]


def plan_text(o: IdentifyOptions) -> str:
    lines = [f'identify: {", ".join(o.params)}; n_p = {o.n_p} (given); limits |i_dq| <= '
             f'{o.i_max:g} A, |omega| <= {o.speed_max:g} rad/s; Ts = {o.Ts:g} s; current loop '
             f'{o.omega_c:.4g} rad/s', '', '| step | what | drive time |', '|---|---|---|']
    total = 0.0
    for s in plan(o):
        total += s.seconds
        lines.append(f'| {s.name} | {s.what} | {"<= " if s.bound else ""}{s.seconds:.2f} s |')
    lines += ['', f'expected duration: at most {total:.1f} s of drive time']
    return '\n'.join(lines)


class Abort(Exception):
    """Raised inside a test: end the run (``what``, ``reason``, ``bad_input``)."""

    def __init__(self, what: str, reason: str, bad_input: bool = False):
        super().__init__(f'{what}: {reason}')
        self.what, self.reason, self.bad_input = what, reason, bad_input


class PI:
    """Discrete PI u = kp (b r - y) + ki Ts sum(r - y) + ff, output clamped, integrator
    held while clamped in the direction of the error (anti-windup)."""

    def __init__(self, kp: float, ki: float, Ts: float, limit: float, b: float = 1.0):
        self.kp, self.ki, self.Ts, self.limit, self.b = kp, ki, Ts, limit, b
        self.x = 0.0

    def __call__(self, r: float, y: float, ff: float = 0.0) -> float:
        e = r - y
        u = self.kp * (self.b * r - y) + self.x + ff
        lim = self.limit
        if u > lim:
            u = lim
            if e < 0.0:
                self.x += self.ki * self.Ts * e
        elif u < -lim:
            u = -lim
            if e > 0.0:
                self.x += self.ki * self.Ts * e
        else:
            self.x += self.ki * self.Ts * e
        return u


@dataclass
class Window:
    """Record indices [start, stop) of one measured stretch of a test."""

    test: str
    start: int
    stop: int
    what: str = ''


@dataclass
class IdentifyResult:
    estimates: dict = field(default_factory=dict)    # name -> Estimate
    extras: dict = field(default_factory=dict)       # name -> Estimate (u_e, T_c, ...)
    facts: dict = field(default_factory=dict)        # delay, V_dc, durations, ...
    windows: list = field(default_factory=list)
    steps: list = field(default_factory=list)        # (test, start record, stop record)
    error: str | None = None                         # 'what: reason' of an abort
    bad_input: bool = False                          # the abort was the user's input's


RECORD_FIELDS = ('k', 't', 'omega', 'i_d', 'i_q', 'u_d', 'u_q', 'u_dc', 'test')


class Session:
    """See the module docstring."""

    def __init__(self, options: IdentifyOptions,
                 on_progress: Callable[[str, int, int, str], None] | None = None,
                 monotonic: Callable[[], float] = time.monotonic):
        options.validate()
        self.o = options
        self.count: dict = {}
        self.gate = SampleGate(self.count, monotonic=monotonic)
        self.result = IdentifyResult()
        self._on_progress = on_progress or (lambda *a: None)
        self._rec: list[tuple] = []
        self._gen: Iterator | None = None
        self.fb: DriveFeedback | None = None
        self.seq0: int | None = None
        self.test = ''
        self.done = False
        self._last: DriveCommand | None = None
        self.tests = options.tests

    # -- the loop ----------------------------------------------------------------
    @property
    def ok(self) -> bool:
        return self.done and self.result.error is None

    @property
    def k(self) -> int:
        """Index of the sample being answered (samples since the first)."""
        return 0 if self.fb is None else self.fb.seq - self.seq0

    def update(self, fb: DriveFeedback, stamp: float) -> DriveCommand | None:
        """One drive sample -> the command answering it (None: a reordered sample)."""
        if self._last is not None and fb.seq == self._last.seq and not self.gate.stale:
            return self._last                 # a resent sample: the same answer again
        if not self.gate.admit(fb):
            return None
        if self.seq0 is None:
            self.seq0 = fb.seq
        self.fb = fb
        if self.done:
            return self._answer(DriveCommand(fb.seq, stamp, 0.0, 0.0, False))
        why = self._check(fb)
        if why:
            self.abort(*why)
            return self._answer(DriveCommand(fb.seq, stamp, 0.0, 0.0, False))
        try:
            if self._gen is None:
                self._gen = self._run()
                u_d, u_q = next(self._gen)
            else:
                u_d, u_q = self._gen.send(None)
        except StopIteration:
            self.done = True
            self._progress('done', 'identification complete, drive disabled')
            return self._answer(DriveCommand(fb.seq, stamp, 0.0, 0.0, False))
        except FitError as exc:
            self.abort(self.test, str(exc))
            return self._answer(DriveCommand(fb.seq, stamp, 0.0, 0.0, False))
        except Abort as exc:
            self.abort(exc.what, exc.reason, exc.bad_input)
            return self._answer(DriveCommand(fb.seq, stamp, 0.0, 0.0, False))
        u_max = fb.u_dc / math.sqrt(3.0)
        if math.hypot(u_d, u_q) > U_ABORT * u_max:
            self.abort(self.test, f'voltage limit: the test needs |u| = {math.hypot(u_d, u_q):.4g} V '
                                  f'of {u_max:.4g} V (u_dc/sqrt(3)); lower --speed-max or --i-max')
            return self._answer(DriveCommand(fb.seq, stamp, 0.0, 0.0, False))
        self._rec.append((self.k, self.k * self.o.Ts, fb.omega, fb.i_d, fb.i_q, u_d, u_q, fb.u_dc,
                          TESTS.index(self.test) if self.test in TESTS else -1))
        return self._answer(DriveCommand(fb.seq, stamp, float(u_d), float(u_q), True))

    def _answer(self, cmd: DriveCommand) -> DriveCommand:
        self._last = cmd
        return cmd

    def check_stale(self, timeout: float, stamp: float) -> DriveCommand | None:
        """Call off the sample path: a drive silent for ``timeout`` s aborts the run;
        returns the disabling command then (None otherwise)."""
        age = self.gate.check_stale(timeout)
        if age is None or self.done:
            return None
        self.abort(self.test or 'drive', f'no drive state for {age * 1e3:.0f} ms (stale): '
                                         'drive disabled')
        seq = self.gate.last_seq
        return self._answer(DriveCommand(seq, stamp, 0.0, 0.0, False)) if seq is not None else None

    def abort(self, what: str, reason: str, bad_input: bool = False) -> None:
        if self.done:
            return
        self.done = True
        self.result.error = f'{what}: {reason}'
        self.result.bad_input = bad_input
        self._progress('abort', f'{what}: {reason}')
        if self._gen is not None:
            self._gen.close()

    def _check(self, fb: DriveFeedback) -> tuple | None:
        o = self.o
        first = self.k == 0
        if fb.state == DriveState.FAULT or int(fb.faults):
            names = ','.join(fault_names(int(fb.faults))) or 'no fault bits'
            if first:
                return ('drive', f'in FAULT ({names}): clear it first (drive_bridge ~/clear_faults)',
                        True)
            return (self.test or 'drive', f'drive fault ({names})')
        if not finite(fb) or not math.isfinite(fb.u_dc):
            return (self.test or 'drive', 'non-finite measurement')
        if first and not fb.u_dc > 0.0:
            return ('drive', f'reports u_dc = {fb.u_dc:g} V: no DC link', True)
        i = math.hypot(fb.i_d, fb.i_q)
        if i > o.i_max:
            return (self.test or 'drive', f'current |i_dq| = {i:.4g} A above the limit '
                                          f'{o.i_max:g} A')
        if abs(fb.omega) > o.speed_max:
            return (self.test or 'drive', f'speed {fb.omega:.4g} rad/s beyond the limit '
                                          f'{o.speed_max:g} rad/s')
        if self.test not in ('', 'enable') and fb.state != DriveState.ENABLED:
            return (self.test, f'the drive left ENABLED (state '
                               f'{fb.state.name if fb.state is not None else "unknown"})')
        return None

    def _progress(self, test: str, text: str) -> None:
        n = len(self.tests)
        i = self.tests.index(test) + 1 if test in self.tests else n
        self._on_progress(test, i, n, text)

    # -- records --------------------------------------------------------------------
    def records(self) -> dict[str, np.ndarray]:
        """Every answered sample: k, t, omega, i_d, i_q, u_d, u_q (the command), u_dc, test."""
        a = np.array(self._rec, dtype=float).reshape(-1, len(RECORD_FIELDS))
        return {name: a[:, j] for j, name in enumerate(RECORD_FIELDS)}

    def _mark(self) -> int:
        return len(self._rec)

    def _window(self, test: str, start: int, what: str = '') -> Window:
        w = Window(test, start, len(self._rec), what)
        self.result.windows.append(w)
        return w

    def _arrays(self, w: Window) -> dict[str, np.ndarray]:
        a = np.array(self._rec[w.start:w.stop], dtype=float)
        return {name: a[:, j] for j, name in enumerate(RECORD_FIELDS)}

    # -- the tests --------------------------------------------------------------------
    def _run(self):
        r = self.result
        for test in self.tests:
            self.test = test
            start = self._mark()
            self._progress(test, next(s.what for s in plan(self.o) if s.name == test))
            yield from getattr(self, '_t_' + test)()
            r.steps.append((test, start, self._mark()))
        r.facts['duration_s'] = self.k * self.o.Ts
        r.facts['V_dc'] = float(np.mean([x[7] for x in self._rec])) if self._rec else math.nan
        for name in list(r.estimates):
            if name not in self.o.params:
                r.extras[name] = r.estimates.pop(name)

    def _meas(self):
        fb = self.fb
        return fb.i_d, fb.i_q, fb.omega

    def _current_pis(self, L_d: float, L_q: float, R: float, u_lim: float) -> None:
        wc = self.o.omega_c
        self.pid = PI(L_d * wc, R * wc, self.o.Ts, u_lim)
        self.piq = PI(L_q * wc, R * wc, self.o.Ts, u_lim)

    def _currents(self, i_d_ref: float, i_q_ref: float):
        """The current PIs, with two feedforwards once their data is known:

        - dead time (after R_s): the voltage error of the inverter is about V per phase
          against the sign of each phase current, the vector (2/3) V sum s_x e^(j phi_x);
          along a phase axis it is (4/3) V, which is the intercept u_e of the R_s fit
          (the rotor was aligned with a phase axis), so V = 3/4 u_e. Added from the
          signs of the *reference* phase currents (smoothed over 2 % of i_max): without
          it a small current sees a +-V relay that the PI can only cross by integrating,
          and a speed loop around it limit-cycles (docs/identify.md, "Dead time").
        - back EMF and decoupling (after accel, eq. 1): so that the loops need not
          integrate a rising back EMF (its ramp would leave a lasting current error).
        """
        i_d, i_q, w = self._meas()
        ff_d = ff_q = 0.0
        V = 0.75 * getattr(self, 'u_e', 0.0)
        if V > 0.0:
            th = self.o.n_p * self.fb.theta
            c, s = math.cos(th), math.sin(th)
            i_al = i_d_ref * c - i_q_ref * s            # the reference in the stator frame
            i_be = i_d_ref * s + i_q_ref * c
            band = 0.02 * self.o.i_max
            v_al = v_be = 0.0
            for phi in (0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0):
                cp, sp = math.cos(phi), math.sin(phi)
                sx = math.tanh((i_al * cp + i_be * sp) / band)
                v_al += cp * sx
                v_be += sp * sx
            v_al *= 2.0 / 3.0 * V
            v_be *= 2.0 / 3.0 * V
            ff_d = v_al * c + v_be * s
            ff_q = -v_al * s + v_be * c
        Phi0 = getattr(self, 'Phi0', None)
        if Phi0 is not None:
            w_e = self.o.n_p * w
            ff_d -= w_e * self.L_q * i_q
            ff_q += w_e * (self.L_d * i_d + Phi0)
        return self.pid(i_d_ref, i_d, ff_d), self.piq(i_q_ref, i_q, ff_q)

    def _n(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.o.Ts)))

    def _t_enable(self):
        for _ in range(50):
            if self.fb.state == DriveState.ENABLED:
                return
            yield 0.0, 0.0
        raise Abort('drive', f'did not enable within 50 samples (state '
                             f'{self.fb.state.name if self.fb.state is not None else "unknown"}): '
                             'is drive_bridge holding it disabled?', bad_input=True)

    # -- at standstill: open-loop voltage along a stator-fixed axis ---------------------
    def _stator(self, U: float, u_q_extra: float = 0.0) -> tuple[float, float]:
        """The voltage U along the stator-fixed axis theta_t, in the drive's dq frame
        (rotated by the measured electrical angle), plus ``u_q_extra`` on the q axis.
        Open loop: the current it drives holds the rotor aligned with theta_t (a
        magnetic spring, damped by the back EMF), so the rotor stays put whatever the
        current sensors' errors (a current loop on measured dq currents lets a sensor
        offset turn the rotor)."""
        d = self.theta_t - self.o.n_p * self.fb.theta
        return U * math.cos(d) + 0.0, U * math.sin(d) + u_q_extra

    def _settle_n(self) -> int:
        tau = getattr(self, 'tau', 0.0)
        return max(self._n(0.05), int(8.0 * tau / self.o.Ts))

    def _t_probe(self):
        o = self.o
        u_max = self.fb.u_dc / math.sqrt(3.0)
        # the axis: the phase axis (a multiple of 60 degrees electrical) nearest the rotor's
        # d axis, where one phase carries the current and the other two -1/2 of it: no
        # phase current near zero, so the inverter's dead-time error stays constant
        sector = math.pi / 3.0
        self.theta_t = round(o.n_p * self.fb.theta / sector) * sector
        self.result.facts['theta_e_aligned'] = self.theta_t
        i_p = I_PROBE * o.i_max
        rate = 0.1 * u_max * o.Ts                      # V per sample
        start = self._mark()
        U = 0.0
        while math.hypot(self.fb.i_d, self.fb.i_q) < i_p:
            U += rate
            if U > 0.5 * u_max:
                raise FitError(f'no current at {U:.4g} V (half the voltage circle): '
                               'is the motor connected?')
            yield self._stator(U)
        n_ramp = self._mark() - start
        for _ in range(self._n(0.2)):
            yield self._stator(U)
        a = self._arrays(self._window('probe', start, 'voltage ramp and hold'))
        i = np.hypot(a['i_d'], a['i_q'])[:n_ramp]
        u = np.hypot(a['u_d'], a['u_q'])[:n_ramp]
        sel = (i > 0.4 * i_p) & (i < 0.98 * i_p)
        if sel.sum() < 5:
            raise FitError(f'the current rose too fast to measure ({sel.sum()} samples between '
                           f'{0.4 * i_p:.3g} and {i_p:.3g} A)')
        R0, _, _, _ = fits.fit_line(i[sel], u[sel])
        tail = slice(n_ramp + self._n(0.1), len(a['k']))
        self.u0 = U
        self.i0 = float(np.mean(a['i_d'][tail]))
        self.R0 = R0 if R0 > 0.0 else U / self.i0
        self.result.facts['R_probe'] = self.R0

    def _t_L_d(self):
        o = self.o
        du = self.R0 * I_STEP_D * o.i_max
        start = self._mark()
        for _ in range(5):
            yield self._stator(self.u0)
        seq = [s for _ in range(2) for h in HALVES_D for s in [1.0] * h + [-1.0] * h]
        for s in seq:
            yield self._stator(self.u0 + s * du)
        a = self._arrays(self._window('L_d', start, 'open-loop d steps'))
        fit = fits.fit_rl(a['i_d'], a['u_d'], o.Ts, valid=np.diff(a['k'], append=a['k'][-1] + 1) == 1,
                          source='L_d: d voltage steps at standstill')
        self.result.estimates['L_d'] = fit.L
        self.result.facts['delay'] = fit.delay
        self.result.facts['R_step_d'] = fit.R.value
        self.delay = fit.delay
        self.R1 = fit.R.value
        self.L_d = fit.L.value
        self.tau = self.L_d / self.R1

    def _t_R_s(self):
        o = self.o
        i_lv, u_lv = [], []
        for f in I_LEVELS:
            U = self.u0 + self.R1 * (f * o.i_max - self.i0)
            for _ in range(self._settle_n()):
                yield self._stator(U)
            start = self._mark()
            for _ in range(self._n(0.2)):
                yield self._stator(U)
            a = self._arrays(self._window('R_s', start, f'i_d = {f * o.i_max:.3g} A'))
            i_lv.append(float(np.mean(a['i_d'])))
            u_lv.append(float(np.mean(a['u_d'])))
        R, u_e = fits.fit_resistance(i_lv, u_lv)
        self.result.estimates['R_s'] = R
        self.result.extras['u_e_d'] = Estimate(u_e.value, u_e.sigma, u_e.source + ' (intercept: '
                                               'inverter voltage error)', 'V')
        self.result.facts['R_levels'] = {'i_d': i_lv, 'u_d': u_lv}
        self.R = R.value
        self.u_e = u_e.value

    def _t_L_q(self):
        o = self.o
        U = self.u_e + self.R * I_BIAS_Q * o.i_max
        for _ in range(self._settle_n()):
            yield self._stator(U)
        h = max(2, int(round(self.tau / o.Ts)))
        du = self.R * I_STEP_Q * o.i_max
        start = self._mark()
        for _ in range(5):
            yield self._stator(U)
        for hh in (h, 2 * h, 3 * h, h, 2 * h, 3 * h):
            for s in [1.0] * hh + [-1.0] * hh:
                yield self._stator(U, s * du)
        a = self._arrays(self._window('L_q', start, 'open-loop q steps, rotor held by the d field'))
        fit = fits.fit_l_io(a['i_q'], a['u_q'], o.Ts,
                            valid=np.diff(a['k'], append=a['k'][-1] + 1) == 1, delay=self.delay,
                            source='L_q: q voltage steps at standstill, rotor free')
        self.result.estimates['L_q'] = fit.L
        self.result.facts['R_step_q'] = fit.R.value
        self.L_q = fit.L.value

    def _release(self):
        """From the open-loop standstill tests to the current loops: the voltage ramped
        to zero, the currents decayed, then the dq current PIs from R_s, L_d, L_q."""
        U = math.hypot(self._last.u_d, self._last.u_q) if self._last is not None else 0.0
        n = self._n(0.05)
        for j in range(n):
            yield self._stator(U * (1.0 - (j + 1) / n))
        for _ in range(self._settle_n()):
            yield 0.0, 0.0
        u_max = self.fb.u_dc / math.sqrt(3.0)
        if not hasattr(self, 'L_q'):
            self.L_q = self.L_d
        self._current_pis(self.L_d, self.L_q, self.R, u_max)
        self.pid.x = self.piq.x = 0.0

    def _t_accel(self):
        o = self.o
        yield from self._release()
        i_a = I_ACCEL * o.i_max
        start = self._mark()
        target = W_ACCEL * o.speed_max
        for _ in range(self._n(3.0)):
            if self.fb.omega >= target:
                break
            yield self._currents(0.0, i_a)
        a = self._arrays(self._window('accel', start, f'i_q = {i_a:.3g} A'))
        w, t = a['omega'], a['t']
        if w[-1] < 0.5 * target:
            raise FitError(f'the rotor reached {w[-1]:.3g} rad/s of {target:.3g} in 3 s with '
                           f'i_q = {i_a:.3g} A: is it locked or loaded?')
        half = slice(len(w) // 2, len(w))
        slope, _, _, _ = fits.fit_line(t[half], w[half])
        self.acc = slope / float(np.mean(a['i_q'][half]))      # rad/s^2 per A (with friction)
        # a first flux for the feedforward: u_q - R i_q against the electrical speed
        Phi0, _, _, _ = fits.fit_line(o.n_p * w[half], a['u_q'][half] - self.R * a['i_q'][half])
        self.Phi0 = Phi0
        self.piq.x -= o.n_p * float(w[-1]) * Phi0             # the integrator hands it over
        self.pid.x -= -o.n_p * float(w[-1]) * self.L_q * float(a['i_q'][-1])
        self.result.facts['Phi_accel'] = Phi0
        self.result.facts['acceleration_per_A'] = self.acc
        ws = min(30.0, o.omega_c / 5.0)
        self.spi = PI(2.0 * ws / self.acc, ws * ws / self.acc, o.Ts, I_REF_MAX * o.i_max)
        self.w_ref = float(self.fb.omega)

    def _rate(self) -> float:
        """The speed reference's slope [rad/s per sample]: what 0.1 i_max accelerates."""
        return W_RAMP * self.acc * self.o.i_max * self.o.Ts

    def _speed_to(self, target: float, n: int):
        """The speed PI for n samples, its reference ramped to ``target``."""
        rate = self._rate()
        for _ in range(n):
            step = max(-rate, min(rate, target - self.w_ref))
            self.w_ref += step
            ff = step / self.o.Ts / self.acc                        # the ramp's current
            yield self._currents(0.0, self.spi(self.w_ref, self.fb.omega, ff))

    def _t_speeds(self):
        o = self.o
        pts = []
        for f in W_POINTS:
            target = f * o.speed_max
            n_ramp = int(abs(target - self.w_ref) / self._rate()) + 1
            yield from self._speed_to(target, n_ramp + self._n(0.4))
            start = self._mark()
            yield from self._speed_to(target, self._n(0.5))
            a = self._arrays(self._window('speeds', start, f'omega = {target:.4g} rad/s'))
            pt = {k: float(np.mean(a[k])) for k in ('omega', 'u_q', 'i_q', 'u_d', 'i_d')}
            pt['alpha'] = fits.fit_line(a['t'], a['omega'])[0]   # what is left of the settling
            pts.append(pt)
        w = [p['omega'] for p in pts]
        Phi, u_e = fits.fit_flux(w, [p['u_q'] for p in pts], [p['i_q'] for p in pts], self.R, o.n_p)
        K_t = o.n_p * Phi.value
        B, T_c = fits.fit_friction(w, [K_t * p['i_q'] for p in pts])
        r = self.result
        r.estimates['Phi'] = Phi
        r.estimates['B'] = B
        r.extras['T_c'] = Estimate(T_c.value, T_c.sigma, 'T_c: Coulomb friction, intercept of '
                                   'the torque at constant speeds', 'N m')
        r.extras['u_e_q'] = Estimate(u_e.value, u_e.sigma, u_e.source + ' (intercept)', 'V')
        r.facts['speed_points'] = pts
        self.Phi, self.B, self.T_c = Phi.value, B.value, T_c.value

    def _t_J(self):
        o = self.o
        lo, hi = W_J[0] * o.speed_max, W_J[1] * o.speed_max
        i_s = (hi - lo) / (self.acc * 0.25)
        i_s = min(0.6 * o.i_max, max(0.1 * o.i_max, i_s))
        skip = self._n(5.0 / o.omega_c)
        segs = []
        yield from self._speed_to(lo, self._n(0.3) + int(abs(lo - self.w_ref) / self._rate()))
        for _ in range(2):
            for sign, done in ((1.0, lambda w: w >= hi), (-1.0, lambda w: w <= lo)):
                start = self._mark()
                for _ in range(self._n(3.0)):
                    if done(self.fb.omega) and self._mark() - start > skip + 3:
                        break
                    yield self._currents(0.0, sign * i_s)
                w = self._window('J', start + skip, f'i_q = {sign * i_s:+.3g} A')
                a = self._arrays(w)
                segs.append((a['t'], a['omega'], a['i_q']))
        self.spi.x = 0.0
        self.w_ref = float(self.fb.omega)
        self.result.estimates['J'] = self._fit_mechanics(segs)

    def _fit_mechanics(self, segs) -> Estimate:
        """J from the torque segments, then B and T_c again with the torque J alpha that the
        speed points' residual acceleration took, and J again (two rounds: converged).

        The current between two samples is not their mean while the back EMF ramps: with
        the voltage held over a period, the ramp n_p Phi alpha bends the current by
        (n_p Phi alpha) Ts^2 / (12 L_q) on average above the chord (docs/identify.md,
        "J"); at the paper's motor 1.5 % of J, so it is added."""
        o, r = self.o, self.result
        K_t = o.n_p * self.Phi
        bent = []
        for t, w, iq in segs:
            alpha = np.gradient(w, t)
            bent.append((t, w, iq + o.n_p * self.Phi * alpha * o.Ts ** 2 / (12.0 * self.L_q)))
        pts = r.facts['speed_points']
        B, T_c = self.B, self.T_c
        for _ in range(2):
            J = fits.fit_inertia(bent, K_t, B, T_c)
            Best, Tce = fits.fit_friction([p['omega'] for p in pts],
                                          [K_t * p['i_q'] - J.value * p['alpha'] for p in pts])
            B, T_c = Best.value, Tce.value
        r.estimates['B'] = Best
        r.extras['T_c'] = Estimate(Tce.value, Tce.sigma, r.extras['T_c'].source, 'N m')
        self.B, self.T_c = B, T_c
        return fits.fit_inertia(bent, K_t, B, T_c)

    def _t_stop(self):
        yield from self._speed_to(0.0, int(abs(self.w_ref) / self._rate()) + self._n(0.3))
        for _ in range(self._n(0.05)):
            yield self._currents(0.0, 0.0)

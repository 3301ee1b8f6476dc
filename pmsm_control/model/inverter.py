"""The simulated inverter around the plant: power stage, command watchdog, current trip.

A real PMSM inverter does more than apply a voltage: it samples the machine once per
control period Ts, holds the last voltage command, takes a new command at the next
PWM update after it arrives, turns its gates off when the commands stop coming
(watchdog) or when the current exceeds a trip level, and stays off after a fault
until the controller acknowledges it. ``Inverter`` is that behaviour, with the
plant of model/pmsm.py (eqs. (1)-(4), ``pmsm_step``) inside, and no I/O: the
motor_sim node feeds it decoded command frames and sends its samples as feedback.

One control period [t_k, t_k + Ts) is integrated in PWM-period pieces (10 pieces of
0.1 ms at Ts = 1 ms and 10 kHz, docs/paper_notes.md). Per piece:
- a command that arrived ``a`` seconds after t_k takes effect at the first PWM
  update at or after ``a`` (``ceil(a / pwm_period)``); a command for sample k in
  lockstep arrives at a = 0 and holds over the whole period, which is the timing of
  the offline simulator (DESIGN.md, "Timing of one sample"). ``pmsm_step`` with
  25 us RK4 substeps gives the same substeps whether it is called once per period
  or once per piece, so lockstep reproduces the offline plant to rounding.
- with the gates on, the plant runs on the held (u_d, u_q); after the piece the
  current magnitude |i_dq| is compared with ``i_trip`` (a drive's hardware trip
  is faster; 0.1 ms resolution is enough for a simulation).
- with the gates off, ``coast_step``: the freewheeling diodes clamp the terminals to
  the DC link, which drives the currents to zero (in L |i| / u_max, 0.2 ms at 10 A),
  and the rotor coasts under T_L and friction.

Command timing, ``InverterSettings.apply_at``:
- ``next_pwm`` (default): as above, a command acts from the first PWM update after
  it arrives; the delay is the transport latency rounded up to the PWM period.
- ``next_period``: a synchronous drive's double-buffered update: every enabling
  command acts from the start of the next control period t_{k+1}, whenever in the
  period it arrived, so the delay is exactly one period (the offline simulator's
  ``computation_delay: 1``, DESIGN.md) as long as the transport keeps below Ts. A
  command that misses its latch (it answers sample k and arrives after t_{k+1})
  acts at the next PWM update. A disable still acts at the next PWM update:
  turning the gates off does not wait.

Command age (``max_command_age``, real-time clock): every command names the sample
it answers. An enabling command answering a sample more than ``max_command_age``
periods before the newest one does not turn the gates on: a drive being enabled
(after a disable or a fault) takes the voltage that catches the rotor at the
speed of the sample it answers, and a rotor that has since reversed makes that a
short circuit. Measured in the seed-7 soak at 2 ms (docs/soak.md): an enable
answering a sample 16 periods old, computed at -30 rad/s and applied at +23 rad/s,
tripped the drive on overcurrent at once. It is refused (the watchdog, armed only
while ENABLED, is not concerned); with the gates on, a late command is still the
newest the drive has and is taken. A disable is never refused.

Which command acted (``applied``): every command carries a ``tag`` (motor_sim: the
DriveCommand's own counter); after each period the inverter reports the tag of the
command that held for most of its PWM updates (ties: the later one), which the
next sample's feedback carries, so that the controller knows what the plant ran on
instead of assuming it (control/delay.py, ``auto``).

Latch misses on purpose (``latch_miss``, ``latch_miss_seed``): with probability
``latch_miss`` per period, seeded, the update at the period's start misses the
enabling commands due then (a late write to the PWM shadow register): they are
carried to the next period's start, where a newer command due at the same update
supersedes them, and the period runs again on the command it started with (that
command is applied twice). A disable is never missed. This is the timing fault of a
real drive whose command sometimes arrives just after its latch.

States: DISABLED (gates off, waiting for enable), ENABLED (gates on), FAULT (gates
off, latched). Faults: ``overcurrent`` (|i_dq| > i_trip), ``command_timeout`` (no
valid command for ``watchdog_timeout`` while ENABLED). A latched fault is cleared
by a disable/enable cycle: a command with enable = 0 received after the fault,
then one with enable = 1 (the DBC's "a 0 to 1 edge clears a latched fault").
The watchdog only runs while ENABLED: a disabled drive expects no commands.

The drive between the controller and the machine (``drive``, a DriveProfile of
model/drive.py; default ``ideal``): with a real drive the plant is advanced by the
drive's power stage and mechanics (``drive_pieces``: modulator angle, DC link, dead
time, cogging and friction; with the gates off ``coast_step`` and the encoder
following the rotor), and ``sample()`` is what the drive *measures* at t_k
(``drive_sample``: encoder angle, estimated speed, sensed currents), taken once per
sample, as the offline simulator takes it (experiments/simulate.py), so that
lockstep with the same drive and seed reproduces the offline run. ``true_sample()``
is the plant's true state (motor_sim's /motor_sim/true_state). The ideal drive
measures the true state and runs ``pmsm_step``, exactly as before the drive model.
The cogging and friction of the drive's mechanics act with the gates on only
(``coast_step`` knows the motor file's B).

The load torque T_L is an active torque (a dynamometer) that acts whatever the
gates do; with ``load_interlock`` set it acts only while ENABLED, as a bench
dynamometer interlocked with the drive's ready signal lets go of a coasting rotor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from pmsm_control._jit import njit
from pmsm_control.config_errors import ConfigError, check_number
from pmsm_control.drive_interface import NO_FAULT, DriveState, Fault
from pmsm_control.model.drive import (IDEAL, P_DELTA, P_MT_CLOCK, P_PLL_KI, P_PLL_KP, P_POS,
                                      P_RES_Q, P_SPEED, P_TS, DriveProfile, initial_state,
                                      pack_drive)
from pmsm_control.model.drive_kernels import drive_coast_angle, drive_pieces, drive_sample
from pmsm_control.model.params import DriveLimits, MotorParams
from pmsm_control.node_params import param_range
from pmsm_control.model.pmsm import I_D, I_Q, OMEGA, THETA, pack_plant, pmsm_step

DISABLED, ENABLED, FAULT = DriveState.DISABLED, DriveState.ENABLED, DriveState.FAULT
OVERCURRENT, COMMAND_TIMEOUT = Fault.OVERCURRENT, Fault.COMMAND_TIMEOUT

TWO_PI = 2.0 * math.pi

#: the drive parameters (model/drive.py, pq) whose change restarts the drive's state
_STRUCTURE = (P_POS, P_DELTA, P_RES_Q, P_SPEED, P_MT_CLOCK, P_PLL_KP, P_PLL_KI, P_TS)

# indices into the coast parameter vector (pack_coast)
_C_LD, _C_LQ, _C_PHI, _C_LDQ, _C_J, _C_B, _C_NP, _C_UMAX = range(8)


APPLY_AT = ('next_pwm', 'next_period')


@dataclass(frozen=True)
class InverterSettings:
    """Timing and protection of the simulated inverter (SI)."""

    # The fields are motor_sim's parameters of the same names (node_params); Ts is
    # ``control_period`` there. watchdog_timeout is longer than drive_bridge's
    # command_timeout (10 ms), so that a dead controller gets the bridge's clean
    # disable first and only a dead bridge (or bus) trips the inverter.
    Ts: float = field(default=1.0e-3, metadata=param_range(1.0e-5, 1.0, name='control_period'))  # [s] Ts: one feedback sample per period
    pwm_period: float = field(default=1.0e-4, metadata=param_range(1.0e-6, 1.0))  # [s] PWM update interval (10 kHz switching); must divide control_period
    watchdog_timeout: float = field(default=20.0e-3, metadata=param_range(1.0e-5, 10.0))  # [s] ENABLED with no valid command this long -> FAULT (longer than the bridge's command_timeout)
    i_trip: float = field(default=15.0, metadata=param_range(0.0, 1.0e3))  # [A] |i_dq| above this -> overcurrent FAULT; keep it equal to the motor file's limits.i_trip
    apply_at: str = field(default='next_pwm', metadata={'choices': APPLY_AT})  # when a command acts: next_pwm (first PWM update after it arrives) or next_period (start of the next control period: exactly one period of delay, a synchronous drive)
    latch_miss: float = field(default=0.0, metadata=param_range(0.0, 1.0))  # probability per period that the update at the period's start misses the enabling commands due then (they act one period later unless superseded; the period repeats the held command); 0: never
    latch_miss_seed: int = field(default=0, metadata=param_range(0, 2**31 - 1, 1))  # seed of the latch misses (the same seed misses the same periods)
    max_command_age: int = field(default=4, metadata=param_range(0, 127, 1))  # [periods] an enabling command answering a sample more than this many periods before the newest one does not turn the gates on (its catch voltage was computed from a rotor state that is gone); 0: off. Real-time clock only

    def validate(self, prefix: str = '') -> None:
        check_number(f'{prefix}control_period', self.Ts, minimum=0.0, strict=True)
        check_number(f'{prefix}pwm_period', self.pwm_period, minimum=0.0, strict=True)
        check_number(f'{prefix}watchdog_timeout', self.watchdog_timeout, minimum=0.0,
                     strict=True)
        check_number(f'{prefix}i_trip', self.i_trip, minimum=0.0, strict=True)
        check_number(f'{prefix}latch_miss', self.latch_miss, minimum=0.0, maximum=1.0)
        if self.apply_at not in APPLY_AT:
            raise ConfigError(f'{prefix}apply_at', f'must be one of {", ".join(APPLY_AT)}, '
                                                   f'got {self.apply_at!r}')
        n = self.Ts / self.pwm_period
        if abs(n - round(n)) > 1e-6 * n:
            raise ConfigError(f'{prefix}pwm_period',
                              f'must divide the control period '
                              f'({self.Ts:g} s / {self.pwm_period:g} s = {n:g})')
        if self.watchdog_timeout < self.Ts:
            raise ConfigError(f'{prefix}watchdog_timeout',
                              f'must be at least one control period ({self.Ts:g} s), '
                              f'got {self.watchdog_timeout:g}')

    @property
    def pieces(self) -> int:
        """PWM updates per control period."""
        return int(round(self.Ts / self.pwm_period))


class InverterSample(NamedTuple):
    """What the inverter measures at t_k = k Ts (SI), and its state then."""

    k: int
    t: float
    omega: float
    theta: float
    i_d: float
    i_q: float
    u_dc: float
    state: DriveState
    faults: Fault


def pack_coast(motor: MotorParams, limits: DriveLimits) -> np.ndarray:
    """Parameter vector of ``coast_step``: the machine with its gates off."""
    return np.array([motor.L_d, motor.L_q, motor.Phi, motor.L_d - motor.L_q, motor.J,
                     motor.B, float(motor.n_p), limits.u_max], dtype=np.float64)


@njit
def coast_step(x, q, T_L, h):
    """Advance ``x = [i_d, i_q, omega, theta]`` by ``h`` s with the gates off.

    The diodes put the DC link against the current: each axis current falls
    linearly towards zero at the rate u_max/L (R_s and the back-EMF are small
    beside u_max and are neglected here; the decay lasts a fraction of a PWM
    period). The rotor follows eq. (2) with the torque of eq. (3) of the decaying
    currents, J domega/dt = T_e - T_L - B omega, integrated with the trapezoidal
    rule (exact for the linear decay, implicit in the friction term). Valid while
    the back-EMF n_p omega Phi stays below u_max; above it a real inverter would
    regenerate through its diodes, which is not modelled.
    """
    i_d0, i_q0, w0 = x[0], x[1], x[2]
    mag = math.sqrt(i_d0 * i_d0 + i_q0 * i_q0)
    i_d1, i_q1 = 0.0, 0.0
    if mag > 0.0:
        f_d = 1.0 - q[_C_UMAX] * h / (mag * q[_C_LD])
        f_q = 1.0 - q[_C_UMAX] * h / (mag * q[_C_LQ])
        i_d1 = i_d0 * f_d if f_d > 0.0 else 0.0
        i_q1 = i_q0 * f_q if f_q > 0.0 else 0.0
    n_p = q[_C_NP]
    T0 = n_p * (q[_C_PHI] * i_q0 + q[_C_LDQ] * i_d0 * i_q0)
    T1 = n_p * (q[_C_PHI] * i_q1 + q[_C_LDQ] * i_d1 * i_q1)
    a = q[_C_B] * h / (2.0 * q[_C_J])
    w1 = (w0 * (1.0 - a) + h * (0.5 * (T0 + T1) - T_L) / q[_C_J]) / (1.0 + a)
    th = x[3] + 0.5 * h * (w0 + w1)
    th -= TWO_PI * math.floor(th / TWO_PI)
    if th >= TWO_PI:
        th = 0.0
    x[0] = i_d1
    x[1] = i_q1
    x[2] = w1
    x[3] = th


@njit
def run_pieces(x, p, q, gates_on, u_d, u_q, T_L, h, j0, j1, i_trip):
    """PWM pieces j0..j1-1 of ``h`` s on one held command: (next piece, tripped, u applied).

    Gates on: ``pmsm_step`` per piece and the trip check after each; it stops after
    the piece that exceeds ``i_trip``. Gates off: ``coast_step`` per piece.
    """
    ud, uq = 0.0, 0.0
    for j in range(j0, j1):
        if gates_on:
            ud, uq = pmsm_step(x, p, u_d, u_q, T_L, h)
            if math.sqrt(x[0] * x[0] + x[1] * x[1]) > i_trip:
                return j + 1, True, ud, uq
        else:
            coast_step(x, q, T_L, h)
    return j1, False, ud, uq


@njit
def run_drive_pieces(x, p, q, xq, pq, gates_on, u_d, u_q, T_L, k, h, j0, j1, i_trip):
    """``run_pieces`` behind a real drive (state xq, parameters pq; model/drive.py):
    PWM pieces j0..j1-1 of control period k. Gates on: ``drive_pieces`` (it stops after
    the piece that exceeds ``i_trip``); gates off: ``coast_step`` per piece with the
    drive's angle and encoder following the rotor."""
    if gates_on:
        return drive_pieces(x, p, xq, pq, u_d, u_q, T_L, k, j0, j1, h, i_trip)
    t_k = k * pq[P_TS]
    for j in range(j0, j1):
        th0 = x[3]
        coast_step(x, q, T_L, h)
        drive_coast_angle(x, xq, pq, th0, t_k + j * h, h)
    return j1, False, 0.0, 0.0


def check_drive(drive: DriveProfile, settings: InverterSettings, key: str = 'drive') -> None:
    """ConfigError if a real ``drive`` does not fit the inverter's timing: its PWM
    frequency must be the inverter's 1 / pwm_period (the dead-time error scales with it)."""
    if drive.is_ideal:
        return
    f = drive.inverter.pwm_frequency
    if abs(f * settings.pwm_period - 1.0) > 1e-9:
        raise ConfigError(f'{key}.inverter.pwm_frequency',
                          f'must be 1 / pwm_period = {1.0 / settings.pwm_period:g} Hz, got {f:g}')


class Inverter:
    """The simulated inverter (module docstring): commands in, samples out.

    ``motor`` is the *true* plant (possibly scaled, e.g. ``Phi`` x 1.3); the
    controller keeps its nominal model. ``load_torque`` [N m] is read at the start
    of each period and at each command that takes effect within it.
    """

    def __init__(self, motor: MotorParams, limits: DriveLimits, settings: InverterSettings,
                 drive: DriveProfile = IDEAL):
        settings.validate()
        self.settings = settings
        self.limits = limits
        self.load_torque = 0.0
        self.load_interlock = False       # True: T_L acts only while ENABLED (a bench dynamometer)
        self.x = np.zeros(4, dtype=np.float64)
        self.set_motor(motor)
        self.xq: np.ndarray | None = None     # the real drive's state (None: ideal)
        self.pq: np.ndarray | None = None
        self._meas: tuple | None = None       # drive_sample's (i_d, i_q, omega, theta) at ...
        self._meas_k = -1                     # ... this sample
        self._next_drive: DriveProfile | None = None
        self.set_drive(drive)
        self.k = 0
        self.state = DISABLED
        self.faults = NO_FAULT
        self.u = (0.0, 0.0)               # command held by the PWM
        self.u_applied = (0.0, 0.0)       # after the circular limit, last piece (diagnostics)
        self.load_applied = 0.0           # T_L of the last piece [N m] (diagnostics)
        self._acknowledged = False        # a disable seen since the fault latched
        # (piece, u_d, u_q, enable, tag): commands waiting for their PWM update
        self._pending: list[tuple[int, float, float, bool, int]] = []
        self._tag = 0                     # tag of the command in force
        self.applied = 0                  # tag of the command that held most of the last period
        self.latch_misses = 0             # periods whose start update missed (latch_miss)
        self._miss_rng = np.random.default_rng(settings.latch_miss_seed)
        self._last_command_t = 0.0        # simulated time of the last valid command [s]
        self.commands = 0                 # valid commands taken
        self.trips = 0                    # faults latched

    # -- configuration ---------------------------------------------------------------
    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the period kernels now, on a scratch
        state, both gate states: the first ``advance`` would otherwise spend ~1 s in
        numba, a second a real-time clock would lose (1000 missed periods at 1 kHz)."""
        x = self.x.copy()
        for gates_on in (True, False):
            run_pieces(x, self.p, self.q, gates_on, 0.0, 0.0, 0.0,
                       self.settings.pwm_period, 0, 1, self.settings.i_trip)
        if self.pq is not None:
            xq = self.xq.copy()
            drive_sample(x, xq, self.pq, 0)
            for gates_on in (True, False):
                run_drive_pieces(x, self.p, self.q, xq, self.pq, gates_on, 0.0, 0.0, 0.0, 0,
                                 self.settings.pwm_period, 0, 1, self.settings.i_trip)

    def set_drive(self, drive: DriveProfile) -> None:
        """The drive between controller and machine (model/drive.py); ConfigError if it
        does not fit the inverter (``check_drive``). The plant's state is kept; a drive
        taking over from the ideal one starts from the plant's angle with no edge seen,
        one replacing a real drive keeps its state (encoder count, estimators), so
        that a live change of a magnitude (noise, dead time, friction) changes only it."""
        check_drive(drive, self.settings)
        self.drive = drive
        if drive.is_ideal:
            self.xq = self.pq = None
            return
        pq = pack_drive(drive, self.motor.n_p, self.limits.V_dc, self.settings.Ts)
        if self.xq is None or self.pq is None or any(
                pq[i] != self.pq[i] for i in _STRUCTURE):
            self.xq = initial_state(self.x, pq)
        self.pq = pq

    def request_drive(self, drive: DriveProfile) -> None:
        """``set_drive`` at the start of the next period (from another thread: a live
        parameter change while the clock runs); checked now (ConfigError)."""
        check_drive(drive, self.settings)
        if not drive.is_ideal:
            pack_drive(drive, self.motor.n_p, self.limits.V_dc, self.settings.Ts)
        self._next_drive = drive

    def set_motor(self, motor: MotorParams) -> None:
        """Change the true plant (parameter-variation experiments); state is kept."""
        self.motor = motor
        self.p = pack_plant(motor, self.limits)
        self.q = pack_coast(motor, self.limits)

    @property
    def t(self) -> float:
        """Time of the current sample t_k = k Ts [s]."""
        return self.k * self.settings.Ts

    @property
    def gates_on(self) -> bool:
        return self.state == ENABLED

    @property
    def disable_pending(self) -> bool:
        """A disable command was received and acts at its PWM update (or period start)."""
        return any(not enable for _, _, _, enable, _ in self._pending)

    # -- the two operations ----------------------------------------------------------
    def command(self, u_d: float, u_q: float, enable: bool, at: float = 0.0,
                late: bool = False, tag: int = 0) -> None:
        """A valid command that arrived ``at`` seconds after t_k (0 in lockstep).

        It takes effect at the first PWM update at or after ``at``; one arriving
        after the last update of this period takes effect at the next period's start.
        With ``apply_at='next_period'`` an enabling command takes effect at the next
        period's start, unless it is ``late`` (it answers a sample older than t_k: it
        missed the latch it was meant for): then at the next PWM update, as a late
        write to a PWM shadow register does, so that it acts over most of the period
        the controller computed it for instead of being overtaken by the next answer.
        ``tag`` names the command in ``applied`` (motor_sim: its frame counter).
        """
        s = self.settings
        if enable and s.apply_at == 'next_period' and not late:
            piece = s.pieces                # the next period's first update
        else:
            piece = max(0, int(math.ceil(at / s.pwm_period - 1e-9)))
        self._last_command_t = self.t + max(at, 0.0)
        self.commands += 1
        self._pending.append((piece, float(u_d), float(u_q), bool(enable), int(tag)))

    def command_now(self, u_d: float, u_q: float, enable: bool, tag: int = 0) -> None:
        """Take a command at once, between periods (a disable while the clock is held)."""
        self.commands += 1
        self._last_command_t = self.t
        self._take(float(u_d), float(u_q), bool(enable), int(tag))

    def advance(self) -> None:
        """Integrate one control period [t_k, t_k + Ts); then k -> k + 1."""
        s = self.settings
        n = s.pieces
        if self._next_drive is not None:
            drive, self._next_drive = self._next_drive, None
            self.set_drive(drive)     # sample k was measured by the old drive (or is now)
        real = self.pq is not None
        if real:
            self._measure()          # the drive samples at t_k before the period runs
        if s.latch_miss > 0.0 and self._miss_rng.random() < s.latch_miss:
            self._miss_latch(n)
        self._pending.sort(key=lambda c: c[0])   # stable: a newer command due at once wins
        j = 0
        held: dict[int, int] = {}                 # tag -> PWM updates it held this period
        while j < n:
            while self._pending and self._pending[0][0] <= j:
                _, u_d, u_q, enable, tag = self._pending.pop(0)
                self._take(u_d, u_q, enable, tag)
            # one compiled call up to the next command (or the trip, or the period end)
            stop = min(self._pending[0][0], n) if self._pending else n
            self.load_applied = T_L = self.load_torque if (
                self.state == ENABLED or not self.load_interlock) else 0.0
            j0, tag = j, self._tag
            if real:
                j, tripped, u_d, u_q = run_drive_pieces(
                    self.x, self.p, self.q, self.xq, self.pq, self.state == ENABLED,
                    self.u[0], self.u[1], T_L, self.k, s.pwm_period, j, stop,
                    s.i_trip)
            else:
                j, tripped, u_d, u_q = run_pieces(self.x, self.p, self.q,
                                                  self.state == ENABLED, self.u[0], self.u[1],
                                                  T_L, s.pwm_period, j, stop,
                                                  s.i_trip)
            held[tag] = held.pop(tag, 0) + j - j0
            self.u_applied = (u_d, u_q)
            if tripped:
                self._trip(OVERCURRENT)
        # the most PWM updates; on a tie the later command (dicts keep insertion order)
        self.applied = max(reversed(held), key=held.__getitem__) if held else self._tag
        # commands that landed after the last PWM update of this period: next period
        self._pending = [(j - n, u_d, u_q, e, t) for j, u_d, u_q, e, t in self._pending]
        self.k += 1
        if self.state == ENABLED and \
                self.t - self._last_command_t > s.watchdog_timeout * (1.0 + 1e-9):
            self._trip(COMMAND_TIMEOUT)

    def _miss_latch(self, n: int) -> None:
        """This period's start update misses: enabling commands due now move to the next
        period's start, where a newer command due there is taken after them and
        supersedes them (a missed command then holds one more period only where none
        newer came); disables still act."""
        due = [c for c in self._pending if c[0] <= 0 and c[3]]
        if not due:
            return
        self.latch_misses += 1
        # first in the list: at the next start a newer command due there is taken after
        # it (the sort is stable) and supersedes it
        self._pending = [(n, u_d, u_q, e, t) for _, u_d, u_q, e, t in due] + \
            [c for c in self._pending if not (c[0] <= 0 and c[3])]

    def sample(self) -> InverterSample:
        """The measurement at t_k (what the feedback frames carry): the drive's
        (``drive_sample``, taken once per sample), the true state for the ideal drive."""
        if self.pq is None:
            return self.true_sample()
        i_d, i_q, omega, theta = self._measure()
        return InverterSample(self.k, self.t, omega, theta, i_d, i_q, self.limits.V_dc,
                              self.state, self.faults)

    def true_sample(self) -> InverterSample:
        """The plant's true state at t_k."""
        x = self.x
        return InverterSample(self.k, self.t, float(x[OMEGA]), float(x[THETA]),
                              float(x[I_D]), float(x[I_Q]), self.limits.V_dc,
                              self.state, self.faults)

    def _measure(self) -> tuple:
        if self._meas_k != self.k:
            m = drive_sample(self.x, self.xq, self.pq, self.k)
            self._meas = tuple(float(v) for v in m)
            self._meas_k = self.k
        return self._meas

    def reset(self, omega: float = 0.0) -> None:
        """Back to rest (or spinning at ``omega``), disabled, no faults, k = 0."""
        self.x[:] = (0.0, 0.0, omega, 0.0)
        if self.pq is not None:
            self.xq = initial_state(self.x, self.pq)
        self._meas_k = -1
        self.k = 0
        self.state = DISABLED
        self.faults = NO_FAULT
        self.u = (0.0, 0.0)
        self._pending.clear()
        self._acknowledged = False

    # -- the state machine -------------------------------------------------------------
    def _take(self, u_d: float, u_q: float, enable: bool, tag: int = 0) -> None:
        self._tag = tag
        if not enable:
            if self.state == FAULT:
                self._acknowledged = True
            else:
                self.state = DISABLED
            self.u = (0.0, 0.0)
            return
        if self.state == FAULT:
            if not self._acknowledged:
                return                      # latched until a disable/enable cycle
            self.faults = NO_FAULT
            self._acknowledged = False
        self.state = ENABLED
        self.u = (u_d, u_q)

    def _trip(self, fault: Fault) -> None:
        self.state = FAULT
        self.faults |= fault
        self._acknowledged = False
        self.u = (0.0, 0.0)
        self.trips += 1

"""The one interface every speed controller implements.

A controller samples the measurement (i_d, i_q, omega) once per control period
``Ts`` and returns the stator voltage command (u_d, u_q) in the rotor frame. The
reference comes from the shared ``ReferenceShaper`` as (omega*, d omega*/dt,
d^2 omega*/dt^2), so every controller sees the same differentiable reference.

Numeric work lives in a *kernel*: a module-level scalar function compiled with
``pmsm_control._jit.njit``::

    kernel(x, p, i_d, i_q, omega, w, dw, ddw) -> (u_d, u_q, d1_hat)

``x`` is the controller's float64 state vector (integrators, observer states),
updated in place; ``p`` is its float64 parameter vector (gains, nominal motor
model, limits, Ts) built by ``pack``. ``d1_hat`` is the controller's estimate of
the lumped disturbance d1 = -T_L/J - B omega/J [rad/s^2] (NaN for controllers
without an observer). The same kernel serves the ROS node (one call per sample)
and the offline simulator (compiled into its loop), so both run the same law.

Computation delay (control/delay.py): a controller built with
``delay_compensation=True`` runs the one-step predictor before its kernel, so the
law sees the state predicted for t_{k+1} (where its command will start acting on a
drive that applies commands one period late) instead of the sample at t_k. For
that the controller keeps ``held``, the command applied over the present period
(its own last output, or what ``hold`` was told was actually sent), and the last
d1_hat. Off, ``step`` runs the kernel exactly as before. ``'auto'`` (the node's
default) predicts where the drive's reports of the command it applied
(``report_applied``) say that it is delayed (control/delay.py, "The applied command").
"""
from __future__ import annotations

import math
from typing import Any, Callable, ClassVar, Mapping, NamedTuple

import numpy as np

from pmsm_control.config_errors import ConfigError
from pmsm_control.control import delay
# Measurement is the plant's (model/params.py); the laws read it, they do not define it.
from pmsm_control.model.params import DriveLimits, Measurement, MotorParams  # noqa: F401

#: delay_compensation's third value: predict where the drive's reports say it is delayed
AUTO = 'auto'


class Reference(NamedTuple):
    """Shaped speed reference: omega* [rad/s], its first and second derivative."""

    w: float
    dw: float = 0.0
    ddw: float = 0.0


class Voltage(NamedTuple):
    """Stator voltage command in the rotor (dq) frame [V]."""

    u_d: float
    u_q: float


class Controller:
    """Base of the five controllers: state and parameter vectors around a kernel.

    Gains come in *sections*: ``sections`` maps a section name (the key in
    config/controllers.yaml and the ROS parameter prefix, e.g. ``bntsmc.c1``) to a
    frozen dataclass with a ``validate(prefix)`` method raising ConfigError.
    BNTSMC+FTDO uses sections ``bntsmc`` and ``ftdo``; BNTSMC only ``bntsmc``.

    Subclasses set ``name``, ``sections``, ``state_size``, ``kernel`` and implement
    ``pack`` (build ``p``) and, where the state is not all zeros at rest,
    ``initial_state``. ``delay_compensation`` (True, False or ``'auto'``) switches
    the one-step predictor of control/delay.py on for every law alike (``'auto'``:
    where the drive's applied reports show one period of delay).
    """

    name: ClassVar[str] = ''
    sections: ClassVar[dict[str, type]] = {}
    state_size: ClassVar[int] = 0
    kernel: ClassVar[Callable[..., tuple[float, float, float]]]
    #: indices of ``x`` that hold counters or flags, not continuous states
    discrete_states: ClassVar[tuple[int, ...]] = ()
    #: True where ``kernel`` returns an estimate of d1 (else NaN)
    has_observer: ClassVar[bool] = False

    def __init__(self, gains: Mapping[str, Any] | None, motor: MotorParams,
                 limits: DriveLimits, Ts: float, delay_compensation: bool | str = False):
        if not (isinstance(delay_compensation, bool) or delay_compensation == AUTO):
            raise ConfigError('delay_compensation',
                              f'must be auto, true or false, got {delay_compensation!r}')
        if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
            raise ValueError(f'control period Ts must be > 0, got {Ts!r}')
        gains = dict(gains or {})
        for section, cls in self.sections.items():
            gains.setdefault(section, cls())
            gains[section].validate(section)
        self.gains = {s: gains[s] for s in self.sections}
        self.motor = motor
        self.limits = limits
        self.Ts = float(Ts)
        self.p = np.asarray(self.pack(gains, motor, limits, self.Ts), dtype=np.float64)
        self.x = np.zeros(self.state_size, dtype=np.float64)
        self.d1_hat = math.nan
        self.delay_compensation = delay_compensation
        self.pd = delay.pack_predictor(motor, self.Ts)   # the predictor's nominal model
        self.xd = delay.initial_state()                  # and its state
        self.applied = delay.AppliedDelay()              # auto: the drive's reports
        self.held = Voltage(0.0, 0.0)   # command applied over the present period [V]
        self.d1_prior = math.nan        # d1 the next prediction uses [rad/s^2]
        self.reset()

    # -- to implement -------------------------------------------------------
    @staticmethod
    def pack(gains: Mapping[str, Any], motor: MotorParams, limits: DriveLimits, Ts: float) -> list[float]:
        raise NotImplementedError

    def initial_state(self, meas: Measurement | None) -> np.ndarray:
        """State vector for a (re)start at measurement ``meas`` (default: zeros)."""
        return np.zeros(self.state_size, dtype=np.float64)

    @property
    def samples_per_cycle(self) -> int:
        """Control periods after which the kernel's schedule repeats (a slower
        speed loop runs every N-th period; 1 for single-rate laws)."""
        return 1

    # -- the interface ------------------------------------------------------
    def reset(self, meas: Measurement | None = None) -> None:
        """Forget all history; optionally start from the measured state.

        For the predictor, the command in flight is unknown after a (re)start: it is
        taken as zero at rest (power-on) and, from a measurement, as the voltage that
        holds the measured currents with d1 balancing the torque (x1' = 0), so the
        measured state predicts itself and a warm start adds no kick.
        """
        self.x[:] = self.initial_state(meas)
        self.d1_hat = math.nan
        self.held = Voltage(0.0, 0.0)
        self.d1_prior = math.nan
        self.xd[:] = delay.initial_state()
        if meas is not None and all(map(math.isfinite, meas)):
            m = self.motor
            self.held = Voltage(*delay.holding_voltage(m, meas.i_d, meas.i_q, meas.omega))
            self.d1_prior = -m.n_p * m.Phi * meas.i_q / m.J

    @property
    def predicting(self) -> bool:
        """The predictor runs at the next step: True, or auto and the drive is delayed."""
        mode = self.delay_compensation
        return mode is True or (mode == AUTO and self.applied.delayed)

    def report_applied(self, lag: int | None) -> None:
        """The drive's report for the period that just ended (before ``step``): lag L =
        (seq - 1) - applied, None without one. Only ``auto`` uses it, for the delay
        estimate (control/delay.py, "The applied command")."""
        if self.delay_compensation == AUTO:
            self.applied.report(lag)

    def step(self, meas: Measurement, ref: Reference) -> Voltage:
        """One control period: measurement and reference in, voltage out.

        With ``delay_compensation`` the kernel gets the state and reference that
        ``delay.predict`` gives for t_k + Ts (eqs. 1, 5 of the nominal model, from the
        sample, the command in flight ``held`` and the last d1_hat); otherwise the sample.
        """
        if self.predicting:
            h = self.held
            i_d, i_q, omega, w, dw, ddw = delay.predict(
                self.xd, self.pd, meas.i_d, meas.i_q, meas.omega, ref.w, ref.dw, ref.ddw,
                h.u_d, h.u_q, self.d1_prior)
            u_d, u_q, self.d1_hat = type(self).kernel(self.x, self.p, i_d, i_q, omega, w, dw, ddw)
        else:
            u_d, u_q, self.d1_hat = type(self).kernel(
                self.x, self.p, meas.i_d, meas.i_q, meas.omega, ref.w, ref.dw, ref.ddw)
            if self.delay_compensation == AUTO:   # no stale prediction when it resumes
                self.xd[delay.X_ID] = self.xd[delay.X_IQ] = self.xd[delay.X_W] = math.nan
        self.d1_prior = self.d1_hat
        self.held = u = Voltage(u_d, u_q)
        return u

    def hold(self, u: Voltage) -> None:
        """The command actually sent for the coming period, where it differs from
        ``step``'s output (a bumpless-transfer offset added to it)."""
        self.held = Voltage(float(u.u_d), float(u.u_q))

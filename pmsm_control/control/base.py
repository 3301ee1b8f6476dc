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
"""
from __future__ import annotations

import math
from typing import Any, Callable, ClassVar, Mapping, NamedTuple

import numpy as np

from pmsm_control.model.params import DriveLimits, MotorParams


class Measurement(NamedTuple):
    """Sampled drive state [A, A, rad/s] (mechanical speed)."""

    i_d: float
    i_q: float
    omega: float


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
    ``initial_state``.
    """

    name: ClassVar[str] = ''
    sections: ClassVar[dict[str, type]] = {}
    state_size: ClassVar[int] = 0
    kernel: ClassVar[Callable[..., tuple[float, float, float]]]

    def __init__(self, gains: Mapping[str, Any] | None, motor: MotorParams,
                 limits: DriveLimits, Ts: float):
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
        self.reset()

    # -- to implement -------------------------------------------------------
    @staticmethod
    def pack(gains: Mapping[str, Any], motor: MotorParams, limits: DriveLimits, Ts: float) -> list[float]:
        raise NotImplementedError

    def initial_state(self, meas: Measurement | None) -> np.ndarray:
        """State vector for a (re)start at measurement ``meas`` (default: zeros)."""
        return np.zeros(self.state_size, dtype=np.float64)

    # -- the interface ------------------------------------------------------
    def reset(self, meas: Measurement | None = None) -> None:
        """Forget all history; optionally start from the measured state."""
        self.x[:] = self.initial_state(meas)
        self.d1_hat = math.nan

    def step(self, meas: Measurement, ref: Reference) -> Voltage:
        """One control period: measurement and reference in, voltage out."""
        u_d, u_q, self.d1_hat = type(self).kernel(
            self.x, self.p, meas.i_d, meas.i_q, meas.omega, ref.w, ref.dw, ref.ddw)
        return Voltage(u_d, u_q)

"""A simulated drive for running a sampled loop in lockstep without ROS or CAN.

``SimDrive`` gives the loop a ``DriveFeedback`` per sample and takes its
``DriveCommand``, as motor_sim does over CAN, with the same parts:

- the ideal profile: model/inverter.py's ``Inverter`` (motor_sim's inverter: plant
  eqs. 1-4, PWM pieces, the voltage circle, watchdog-free here, overcurrent trip,
  gates off after a disable or a fault);
- any other profile (config/drives/, model/drive.py): the drive kernels of
  model/drive_kernels.py between loop and plant, exactly as the offline simulator
  runs them (``drive_sample`` for the measurement, ``drive_pieces`` for the power
  stage and mechanics), plus the inverter's state machine (enable, trip, disable).

The plant is the *true* motor (e.g. ``MotorParams().scaled(R_s=1.3)``); the loop
knows nothing of it. Used by identify's tests and benchmark (test/test_identify.py,
benchmarks/bench_identify.py) and by ``identify_offline``.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from pmsm_control.drive_interface import NO_FAULT, DriveCommand, DriveFeedback, DriveState, Fault
from pmsm_control.model.drive import IDEAL, DriveProfile, initial_state, pack_drive
from pmsm_control.model.drive_kernels import drive_coast_angle, drive_pieces, drive_sample
from pmsm_control.model.inverter import Inverter, InverterSettings, coast_step, pack_coast
from pmsm_control.model.params import DriveLimits, MotorParams
from pmsm_control.model.pmsm import pack_plant


class SimDrive:
    """One drive: ``feedback()`` for sample k, ``apply(cmd)`` integrates period k."""

    def __init__(self, motor: MotorParams, limits: DriveLimits, profile: DriveProfile = IDEAL,
                 Ts: float = 1.0e-3, load_torque: float = 0.0):
        self.motor, self.limits, self.profile, self.Ts = motor, limits, profile, Ts
        self.load_torque = load_torque
        self.k = 0
        if profile.is_ideal:
            self.inv = Inverter(motor, limits, InverterSettings(Ts=Ts, i_trip=limits.i_trip,
                                                                watchdog_timeout=10.0))
            self.inv.load_torque = load_torque
        else:
            self.inv = None
            self.xp = np.zeros(4)
            self.pp = pack_plant(motor, limits)
            self.pc = pack_coast(motor, limits)
            self.pq = pack_drive(profile, motor.n_p, limits.V_dc, Ts)
            self.xq = initial_state(self.xp, self.pq)
            self.pieces = profile.pieces(Ts)
            self.state = DriveState.DISABLED
            self.faults = NO_FAULT
            self._ack = False
            self._meas = (0.0, 0.0, 0.0, 0.0)

    @property
    def true_state(self) -> tuple[float, float, float, float]:
        """(i_d, i_q, omega, theta) of the plant now."""
        x = self.inv.x if self.inv is not None else self.xp
        return tuple(float(v) for v in x)

    @property
    def drive_state(self) -> DriveState:
        return self.inv.state if self.inv is not None else self.state

    def feedback(self) -> DriveFeedback:
        """Sample k (seq = k) as drive_bridge would publish it."""
        if self.inv is not None:
            s = self.inv.sample()
            return DriveFeedback(s.k, s.t, s.omega, s.theta, s.i_d, s.i_q, s.u_dc, s.state,
                                 s.faults)
        i_d, i_q, w, th = drive_sample(self.xp, self.xq, self.pq, self.k)
        return DriveFeedback(self.k, self.k * self.Ts, float(w), float(th), float(i_d),
                             float(i_q), self.limits.V_dc, self.state, self.faults)

    def apply(self, cmd: DriveCommand | None) -> None:
        """The command answering sample k holds over [t_k, t_k+1); then k -> k + 1.
        None: no answer (the last command is held, as a drive's PWM does)."""
        if self.inv is not None:
            if cmd is not None:
                self.inv.command(cmd.u_d, cmd.u_q, cmd.enable)
            self.inv.advance()
            self.k = self.inv.k
            return
        if cmd is not None:
            self._take(cmd)
        h = self.Ts / self.pieces
        if self.state == DriveState.ENABLED:
            _, tripped, _, _ = drive_pieces(self.xp, self.pp, self.xq, self.pq, self._u[0],
                                            self._u[1], self.load_torque, self.k, 0, self.pieces,
                                            h, self.limits.i_trip)
            if tripped:
                self.state = DriveState.FAULT
                self.faults |= Fault.OVERCURRENT
                self._ack = False
        else:
            for j in range(self.pieces):
                th = float(self.xp[3])
                coast_step(self.xp, self.pc, self.load_torque, h)
                drive_coast_angle(self.xp, self.xq, self.pq, th, self.k * self.Ts + j * h, h)
        self.k += 1

    def _take(self, cmd: DriveCommand) -> None:
        if not cmd.enable:
            if self.state == DriveState.FAULT:
                self._ack = True
            else:
                self.state = DriveState.DISABLED
            self._u = (0.0, 0.0)
            return
        if self.state == DriveState.FAULT:
            if not self._ack:
                return
            self.faults = NO_FAULT
        self.state = DriveState.ENABLED
        self._u = (cmd.u_d, cmd.u_q)

    _u = (0.0, 0.0)


def run_lockstep(drive: SimDrive, update: Callable[[DriveFeedback, float], DriveCommand | None],
                 finished: Callable[[], bool], max_samples: int, after: int = 5) -> int:
    """Feed the drive's samples to ``update`` until ``finished()`` (then ``after``
    more samples, answered as the loop answers them: a disable) or ``max_samples``;
    returns the samples run."""
    n = 0
    tail = None
    while n < max_samples:
        fb = drive.feedback()
        cmd = update(fb, fb.stamp)
        drive.apply(cmd)
        n += 1
        if finished():
            tail = after if tail is None else tail - 1
            if tail <= 0:
                break
    return n


def identify_offline(motor: MotorParams, limits: DriveLimits, options, profile: DriveProfile = IDEAL,
                     on_progress=None, max_seconds: float = 60.0):
    """An identification run (session.py) against the simulated drive with the *true*
    plant ``motor``, in lockstep: (session, drive) after the drive is left disabled."""
    from pmsm_control.identify.session import Session
    drive = SimDrive(motor, limits, profile, options.Ts)
    session = Session(options, on_progress=on_progress)
    run_lockstep(drive, session.update, lambda: session.done, int(max_seconds / options.Ts))
    return session, drive

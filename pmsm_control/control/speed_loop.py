"""The sampled speed loop without ROS: one drive sample in, one command out.

``SpeedLoop.update(feedback, stamp) -> DriveCommand | None`` is the whole loop of
speed_controller, in the spirit of ros2_control's read -> update -> write: the
caller reads a typed ``DriveFeedback`` (drive_interface.py) from wherever it comes
(a /drive/state message, or the bridge's CAN reader directly inside drive_stack),
and writes the returned ``DriveCommand`` to the drive. What the loop decides:

- sequence (control/sample_gate.py, the rules every loop answering the drive
  shares): a sample whose seq is not newer than the last one is a duplicate or a
  reordered sample and gets no answer (None); one far behind (``REORDER_WINDOW``)
  is a restarted source, taken and counted; a jump forward counts the lost samples;
- stale state: ``check_stale(now)`` (called by a watchdog, off the sample path)
  reports a source silent for more than ``state_timeout`` and returns the
  disabling command; the next sample restarts the law from the measured state;
- restart: on the first sample, after a stale period, after a non-finite
  measurement and while the drive is not ENABLED (no current flows: the law would
  only wind up), the law restarts from the measurement (``BumplessLaw.restart``);
  while the drive is not ENABLED the answer enables it with the voltage that holds
  zero current at the measured speed (``catch_voltage``: eq. (1) at i = 0, the
  back EMF, so that a spinning rotor is caught without a short-circuit current:
  zero voltage shorts the paper's motor turning at 25 rad/s into its 15 A trip
  level in about 1.6 ms). A rotor faster than that voltage can hold (back EMF
  beyond the circle |u| <= V_dc/sqrt(3); the laws keep i_d = 0, no field
  weakening) cannot be caught: current would flow whatever the drive applies, so
  the answer stays enable off until the rotor has slowed (counted as
  ``catch_refused``); the law runs from the next sample (restarted there from that
  sample's measurement), so the power stage starts from the machine's own state,
  not from a voltage of a law about to restart (with a real drive's noisy
  measurement the two differ);
- setpoint: ``set_setpoint`` rejects NaN/inf and clamps to +/-``speed_limit``;
- faults: a non-finite measurement is answered with zero voltage, enable off;
- applied command: the sample's ``applied`` (which command the drive ran on over the
  period just measured) goes to the law as the lag L = seq - 1 - applied, which
  ``delay_compensation: auto`` uses (control/delay.py); with ``max_command_lag`` set,
  an L beyond it in ``LAG_SAMPLES`` samples in a row answers enable=0 (``lag_holds``)
  until ``LAG_SAMPLES`` samples in a row report L within it, and the law restarts
  from there. The disable answers report their lag too (the bridge maps a disable
  frame that answers a sample back to it), so the link is watched with the gates
  off; only where no report comes at all (a drive or bridge that does not map
  them) is the drive enabled again after ``LAG_HOLD`` samples to probe the link.

Every event is counted in ``count`` and reported through ``on_event(level, text,
throttle_key)`` (the node logs it). Not thread-safe by itself: the node serializes
``update``, ``check_stale``, ``reconfigure`` and the setpoint with one lock.
"""
from __future__ import annotations

import math
import time
from typing import Callable

from pmsm_control.control.base import Measurement
from pmsm_control.control.bumpless import BumplessLaw
from pmsm_control.control.delay import holding_voltage
from pmsm_control.control.loop_timing import TimeStats
from pmsm_control.control.sample_gate import REORDER_WINDOW, SampleGate, finite  # noqa: F401
from pmsm_control.control.speed_controller_params import SpeedControllerConfig
from pmsm_control.drive_interface import DriveCommand, DriveFeedback, DriveState

COUNTERS = ('samples', 'seq_gaps', 'dropped_reordered', 'dropped_duplicate', 'seq_resets',
            'bad_layout', 'bad_measurement', 'setpoints_rejected', 'setpoints_clamped',
            'stale_faults', 'drive_not_enabled', 'catch_refused', 'lag_holds',
            'param_changes_applied',
            'param_changes_rejected')

#: samples in a row whose applied command lags more than max_command_lag before the
#: loop holds the drive off (one late sample is a missed latch, not a slow link), and
#: samples in a row within it before the hold ends (one quick answer in a slow spell
#: is not a link that has come back: enabling on it enabled into the next late spell)
LAG_SAMPLES = 3
#: samples the drive is held off with no report at all before it is enabled again to
#: see whether the link has come back
LAG_HOLD = 50

#: on_event(level, text, throttle_key): level 'info', 'warning' or 'error'; events
#: with a throttle_key may repeat every sample: the receiver rate-limits each key
EventSink = Callable[[str, str, 'str | None'], None]


def _ignore(level: str, text: str, throttle_key: str | None) -> None:
    pass


class SpeedLoop:
    """See the module docstring."""

    def __init__(self, config: SpeedControllerConfig, on_event: EventSink = _ignore,
                 monotonic: Callable[[], float] = time.monotonic):
        self.config = config
        self.law = BumplessLaw(config.make_controller(), config.make_shaper(),
                               config.loop.transfer_tau)
        self._on_event = on_event
        self._monotonic = monotonic
        self.count = dict.fromkeys(COUNTERS, 0)
        self.gate = SampleGate(self.count, on_event, monotonic)
        self.step_time = TimeStats()
        self.setpoint_raw = 0.0      # last accepted setpoint [rad/s]
        self.setpoint = 0.0          # ... clamped to speed_limit: what the law tracks
        self.drive_state: DriveState | None = None
        self.faults = 0
        self._need_restart = True    # first sample (and after any fault)
        self._late_run = 0           # samples in a row whose applied command lags too far
        self._good_run = 0           # samples in a row within it (the hold ends at LAG_SAMPLES)

    @property
    def last_seq(self) -> int | None:
        return self.gate.last_seq

    @property
    def stale(self) -> bool:
        return self.gate.stale

    # -- read -> update -> write ---------------------------------------------------
    def update(self, fb: DriveFeedback, stamp: float) -> DriveCommand | None:
        """One drive sample -> the command answering it (None: no answer is due)."""
        gate = self.gate
        if not gate.admit(fb):
            return None
        seq = fb.seq
        if gate.resumed:
            self._on_event('info', f'drive state back at seq {seq}: restarting the law from '
                           'the measured state', None)
        self.drive_state, self.faults = fb.state, fb.faults
        if not finite(fb):
            # A broken sample must not reach the law (its integrators would keep NaN).
            self.count['bad_measurement'] += 1
            self._on_event('error', f'non-finite measurement at seq {seq}: command disabled',
                           'bad_measurement')
            self._need_restart = True
            return DriveCommand(seq, stamp, 0.0, 0.0, False)
        # the drive's report: periods between the sample the applied command answered
        # and the start of the period just measured (control/delay.py, auto)
        lag = seq - 1 - fb.applied if fb.applied >= 0 else None
        limit = self.config.loop.max_command_lag
        if limit and lag is not None and lag > limit:
            self._late_run += 1
            self._good_run = 0
        elif lag is not None:
            self._good_run += 1
            if self._late_run < LAG_SAMPLES or self._good_run >= LAG_SAMPLES:
                self._late_run = 0
        elif self._late_run >= LAG_SAMPLES:
            # no report (applied -1) to see the link come back by; after LAG_HOLD
            # samples the drive is enabled again, which probes it
            self._good_run = 0
            self._late_run += 1
            if self._late_run >= LAG_SAMPLES + LAG_HOLD:
                self._late_run = 0
        if limit and self._late_run >= LAG_SAMPLES:
            # dead time beyond what the predictor compensates: the loop would ring up
            # (measured: 12 periods of delay at 2 ms grew an i_d oscillation into an
            # overcurrent trip); hold the drive off until a report is back within
            self.count['lag_holds'] += 1
            self._need_restart = True
            late = f'{lag} periods' if lag is not None else \
                'more than max_command_lag periods (gates off now: no report)'
            self._on_event('error', f'the drive applies commands {late} after their sample '
                           f'(max_command_lag {limit}): enable=0', 'lag_holds')
            return DriveCommand(seq, stamp, 0.0, 0.0, False)
        meas = Measurement(fb.i_d, fb.i_q, fb.omega)
        enabled = fb.state == DriveState.ENABLED
        if not enabled:
            # Power stage off: no current flows whatever we command, so the law would
            # only wind up. Keep it at the measured state until the drive runs.
            self.count['drive_not_enabled'] += 1
            self._need_restart = True
        if self._need_restart:
            self.law.restart(meas)
            self._need_restart = not enabled
        if not enabled:
            u = self.catch_voltage(fb.omega)
            if u is None:
                self.count['catch_refused'] += 1
                self._on_event('warning', f'rotor at {fb.omega:.1f} rad/s: its back EMF is beyond '
                               'the voltage circle, not enabling until it slows', 'catch_refused')
                return DriveCommand(seq, stamp, 0.0, 0.0, False)
            return DriveCommand(seq, stamp, *u, True)
        t0 = time.perf_counter_ns()
        u = self.law.step(meas, self.setpoint, lag)
        self.step_time.add(time.perf_counter_ns() - t0)
        return DriveCommand(seq, stamp, u.u_d, u.u_q, True)

    def catch_voltage(self, omega: float) -> tuple[float, float] | None:
        """(u_d, u_q) that enables the drive on a rotor turning at ``omega`` [rad/s]
        with no current: the holding voltage of eq. (1) at i_d = i_q = 0 (u_q = n_p
        omega Phi, control/delay.py holding_voltage); None where it is beyond the
        voltage circle (the rotor is too fast to catch)."""
        c = self.law.controller
        u_d, u_q = holding_voltage(c.motor, 0.0, 0.0, omega)
        if math.hypot(u_d, u_q) > c.limits.u_max:
            return None
        return u_d, u_q

    @property
    def d1_hat(self) -> float:
        """The law's disturbance estimate after the last step [rad/s^2] (NaN: none)."""
        return self.law.d1_hat

    # -- stale state ----------------------------------------------------------------
    def check_stale(self, stamp: float) -> DriveCommand | None:
        """The disabling command while the source is silent for more than
        state_timeout (repeated on every call, so that a bridge that reconnects also
        gets it); None while samples come, or before the first one."""
        gate = self.gate
        if gate.last_seq is None:
            return None                  # nothing received yet: waiting, not a fault
        age = gate.check_stale(self.config.loop.state_timeout)
        if age is not None:
            self._need_restart = True
            self._on_event('error', f'no drive state for {age * 1e3:.1f} ms (> state_timeout): '
                           'zero voltage, enable=0', None)
        if not gate.stale:
            return None
        return self.disable_command(stamp)

    def disable_command(self, stamp: float) -> DriveCommand | None:
        """Zero voltage, enable off, answering the newest sample (None before any)."""
        if self.gate.last_seq is None:
            return None                  # never talked to a drive
        return DriveCommand(self.gate.last_seq, stamp, 0.0, 0.0, False)

    # -- setpoint and parameters -------------------------------------------------------
    def set_setpoint(self, r: float) -> bool:
        """A new speed setpoint [rad/s]; False (and the old one kept) if not finite."""
        if not math.isfinite(r):
            self.count['setpoints_rejected'] += 1
            self._on_event('warning', f'/speed_ref {r!r} rejected (not finite); keeping '
                           f'{self.setpoint:g} rad/s', 'setpoints_rejected')
            return False
        self.setpoint_raw = r
        self.setpoint = self._clamp(r, count=True)
        return True

    def _clamp(self, r: float, count: bool) -> float:
        limit = self.config.loop.speed_limit
        if abs(r) <= limit:
            return r
        if count:
            self.count['setpoints_clamped'] += 1
            self._on_event('warning', f'/speed_ref {r:g} rad/s clamped to +/-speed_limit = '
                           f'{limit:g} rad/s', 'setpoints_clamped')
        return math.copysign(limit, r)

    def build_law(self, config: SpeedControllerConfig) -> tuple:
        """The parts of a law built from ``config`` (raises ConfigError/ValueError), to
        hand to ``reconfigure``: built before anything changes, so that a bad change
        leaves the running loop untouched."""
        return config.make_controller(), config.make_shaper(), config.loop.transfer_tau

    def reconfigure(self, config: SpeedControllerConfig, law: tuple | None = None) -> None:
        """Take validated parameters; ``law`` (from build_law): hand over to it at the
        next sample, bumplessly; None: only the loop settings change."""
        self.config = config
        if law is not None:
            self.law.replace(*law)
        self.setpoint = self._clamp(self.setpoint_raw, count=False)

    def status(self) -> str:
        """'waiting', 'stale', 'drive_not_enabled' or 'running'."""
        if self.gate.last_seq is None:
            return 'waiting'
        if self.gate.stale:
            return 'stale'
        if self.drive_state != DriveState.ENABLED:
            return 'drive_not_enabled'
        return 'running'

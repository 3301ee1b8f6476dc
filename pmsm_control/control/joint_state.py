"""The rotor as a joint: what sensor_msgs/JointState carries for observers (no ROS here).

speed_controller publishes one JointState per drive sample (docs/speed_controller.md):

- position [rad]: the mechanical rotor angle, *unwrapped*. The drive reports theta in
  [0, 2 pi) (drive_can/protocol.py); a joint position is continuous, so each sample
  adds the step from the last one, taken as the multiple of 2 pi that lies nearest
  to what the speed predicts over the samples between them (trapezoid of the two
  speeds times the seq gap times Ts). That is right while the speed's prediction is
  within pi of the true step: at Ts = 1 ms for any speed error below 3000 rad/s;
- velocity [rad/s]: the measured mechanical speed omega of the sample;
- effort [N m]: the electromagnetic torque estimated from the sample's measured
  currents with the controller's nominal motor model, eq. (3) in the paper's
  convention (docs/paper_notes.md): T_e = n_p (Phi i_q + (L_d - L_q) i_d i_q). It is
  the torque the motor applies (what a joint's effort means), not the load: the load
  estimate of the observer is -J d1_hat - B omega (d1 = -T_L/J - B omega/J), on /d1_hat.
"""
from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def electromagnetic_torque(motor, i_d: float, i_q: float) -> float:
    """T_e [N m] of eq. (3) for ``motor`` (MotorParams) at the currents i_d, i_q [A]."""
    return motor.n_p * (motor.Phi * i_q + (motor.L_d - motor.L_q) * i_d * i_q)


class JointPosition:
    """Unwraps the drive's theta in [0, 2 pi) into a continuous position (module doc)."""

    def __init__(self, period: float):
        self.period = float(period)       # Ts [s], the drive's sample period
        self.position = math.nan          # [rad] after the latest sample
        self._seq = 0
        self._theta = 0.0
        self._omega = 0.0

    def update(self, seq: int, theta: float, omega: float) -> float:
        """The position [rad] at sample ``seq`` (theta [rad], omega [rad/s] measured)."""
        if not (math.isfinite(theta) and math.isfinite(omega)):
            return self.position          # a bad measurement moves nothing
        if math.isnan(self.position) or seq < self._seq:
            self.position = theta         # the first sample (or a restarted drive)
        else:
            predicted = 0.5 * (omega + self._omega) * (seq - self._seq) * self.period
            step = theta - self._theta
            step += TWO_PI * round((predicted - step) / TWO_PI)
            self.position += step
        self._seq, self._theta, self._omega = seq, theta, omega
        return self.position

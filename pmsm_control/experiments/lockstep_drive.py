"""The simulated inverter's lockstep clock behind the controller's loop, in one process (no ROS, no bus).

The real parts of motor_sim and speed_controller without the bus: ``Inverter``
(model/inverter.py) clocked by ``LockstepLoop`` (model/sim_loop.py), and
``SpeedLoop`` (control/speed_loop.py) answering each sample. The glue does what
drive_bridge does: each command frame gets a rolling 8-bit counter, and the
inverter's ``applied`` counter is mapped back to the seq that command answered
(DriveLink.applied_seq's rule). Deterministic: the latch misses are seeded.
"""
from __future__ import annotations

import numpy as np

from pmsm_control.config_files import package_config
from pmsm_control.control.speed_controller_params import build_config
from pmsm_control.control.speed_loop import SpeedLoop
from pmsm_control.drive_interface import COUNTER_MODULO, DriveFeedback, DriveState
from pmsm_control.model.inverter import Inverter, InverterSettings
from pmsm_control.model.params import load_motor_file
from pmsm_control.model.sim_loop import LockstepLoop, ReceivedCommand

REF = 62.831853          # 600 r/min
LOAD = 3.0               # N m, over [0.6, 1.1) s


def run(delay_compensation, apply_at='next_period', latch_miss=0.0, seed=1,
        duration=1.6, **params):
    """One load-step run -> (rows t, omega, i_q, state per sample; inverter; loop)."""
    motor, limits = load_motor_file(package_config('motor.yaml'))
    inv = Inverter(motor, limits, InverterSettings(apply_at=apply_at, latch_miss=latch_miss,
                                                   latch_miss_seed=seed))
    loop = SpeedLoop(build_config({'delay_compensation': delay_compensation, **params}))
    loop.set_setpoint(REF)
    answers = [-1] * COUNTER_MODULO       # command counter -> seq it answered
    counter = 0
    queue: list[ReceivedCommand] = []
    rows = []

    def send(s):
        nonlocal counter
        a = answers[inv.applied % COUNTER_MODULO]
        a = a if 0 < s.k - a < COUNTER_MODULO // 2 else -1
        fb = DriveFeedback(s.k, s.t, s.omega, s.theta, s.i_d, s.i_q, s.u_dc,
                           DriveState(s.state), s.faults, a)
        cmd = loop.update(fb, s.t)
        answers[counter] = cmd.seq
        queue.append(ReceivedCommand(s.k % COUNTER_MODULO, cmd.u_d, cmd.u_q, cmd.enable,
                                     0.0, counter))
        counter = (counter + 1) % COUNTER_MODULO
        rows.append((s.t, s.omega, s.i_q, int(s.state)))

    clock = LockstepLoop(inv, send, lambda timeout: queue.pop(0) if queue else None)
    for k in range(int(round(duration / inv.settings.Ts))):
        inv.load_torque = LOAD if 0.6 <= k * inv.settings.Ts < 1.1 else 0.0
        clock.period()
    return np.array(rows), inv, loop


def figures(rows) -> dict:
    """Load dip [rad/s], steady speed error and i_q ripple (RMS, after 1.4 s), worst speed
    error after the load is removed (from 1.3 s) [rad/s], tripped."""
    t, w, iq, state = rows.T
    late, load = t > 1.4, (t >= 0.6) & (t < 1.1)
    return dict(dip=float(REF - w[load].min()),
                speed_error_rms=float(np.sqrt(np.mean((w[late] - REF) ** 2))),
                iq_ripple_rms=float(np.std(iq[late])),
                speed_error_max=float(np.max(np.abs(w[t > 1.3] - REF))),
                tripped=bool((state == int(DriveState.FAULT)).any()))

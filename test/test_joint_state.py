"""control/joint_state.py: the rotor as a joint, the unwrapped angle and the torque."""
import math

import numpy as np

from pmsm_control.control.joint_state import JointPosition, electromagnetic_torque
from pmsm_control.model.params import MotorParams
from pmsm_control.model.pmsm import PMSM

TS = 1e-3


def test_the_position_is_the_integral_of_the_speed_across_wraps_both_ways():
    # A speed profile up to +-300 rad/s (0.3 rad per sample), wrapped into [0, 2 pi) as
    # the drive reports it, with a lost sample now and then (a seq gap)
    t = np.arange(0, 2.0, TS)
    omega = 300.0 * np.sin(2 * np.pi * t)
    true = np.concatenate([[1.0], 1.0 + np.cumsum(0.5 * (omega[1:] + omega[:-1]) * TS)])
    j = JointPosition(TS)
    got = {}
    for k in range(len(t)):
        if k % 97 == 50:
            continue                                   # lost on the way
        got[k] = j.update(k, true[k] % (2 * math.pi), omega[k])
    ks = np.array(sorted(got))
    err = np.array([got[k] for k in ks]) - true[ks]
    assert np.max(np.abs(err)) < 1e-9, np.max(np.abs(err))
    assert np.ptp(true) > 60.0                        # about 15 turns, forward and back


def test_a_resent_sample_a_restart_and_a_bad_measurement():
    j = JointPosition(TS)
    assert j.update(10, 6.2, 100.0) == 6.2
    p = j.update(11, 0.0168, 100.0)                   # wrapped: one step of 0.1 rad
    assert abs(p - (6.2 + 0.1)) < 2e-3
    assert j.update(11, 0.0168, 100.0) == p          # the same sample again: no step
    assert j.update(12, math.nan, 100.0) == p        # no angle: the position stays
    assert j.update(3, 1.0, 0.0) == 1.0              # seq went back: a new drive, start over


def test_the_effort_is_the_plants_electromagnetic_torque_eq_3():
    ipm = MotorParams(L_d=2.0e-3, L_q=5.0e-3)          # reluctance torque too
    plant = PMSM(ipm)
    plant.reset(i_d=-3.0, i_q=7.5)
    assert math.isclose(electromagnetic_torque(ipm, -3.0, 7.5), plant.T_e, rel_tol=1e-12)
    surface = MotorParams()
    assert math.isclose(electromagnetic_torque(surface, 0.0, 2.0),
                        surface.n_p * surface.Phi * 2.0, rel_tol=1e-12)

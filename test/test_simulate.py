"""experiments/simulate.py: the compiled loop equals stepping the same parts one by one."""
import math

import numpy as np
import pytest

from pmsm_control.control.base import Measurement
from pmsm_control.control.registry import make_controller
from pmsm_control.control.shaper import ReferenceShaper
from pmsm_control.experiments.scenario import Piecewise, Scenario
from pmsm_control.experiments.simulate import COL, TRACE_COLUMNS, loop_for, simulate
from pmsm_control.model.params import DriveLimits, MotorParams
from pmsm_control.model.pmsm import PMSM

TS = 1e-4
SC = Scenario('unit', 0.06, TS, Piecewise((0.0, 0.03), (62.83, 30.0)),
              Piecewise((0.0, 0.02, 0.04), (0.5, 2.0, 0.5)), plant={'Phi': 1.2, 'J': 0.9})


def reference_trace(name, motor, limits, tau):
    """DESIGN.md timing, one Python call per part and sample."""
    ctrl = make_controller(name, None, motor, limits, TS)
    plant = PMSM(motor.scaled(**SC.plant), limits)
    shaper = ReferenceShaper(tau, TS)
    rows = []
    for k in range(SC.steps):
        t = k * TS
        r, T_L = SC.speed_ref(t + 1e-9), SC.load_torque(t + 1e-9)
        meas = plant.measure()
        u = ctrl.step(meas, shaper.step(r))
        u_d, u_q = plant.step(u.u_d, u.u_q, T_L, TS)
        rows.append([t, r, meas.omega, meas.i_d, meas.i_q, u_d, u_q, ctrl.d1_hat, T_L])
    return np.array(rows)


@pytest.mark.parametrize('name', ['pi', 'bntsmc_ftdo'])
def test_compiled_loop_matches_per_sample_stepping(name):
    motor, limits = MotorParams(), DriveLimits()
    run = simulate(SC, make_controller(name, None, motor, limits, TS), motor, limits, 0.03)
    ref = reference_trace(name, motor, limits, 0.03)
    assert run.trace.shape == (600, len(TRACE_COLUMNS))
    np.testing.assert_allclose(run.trace, ref, rtol=1e-9, atol=1e-9, equal_nan=True)
    assert run.true.Phi == pytest.approx(1.2 * motor.Phi) and run.nominal == motor
    # breakpoints act from the sample at their time
    tl = run.column('load_torque')
    assert tl[199] == 0.5 and tl[200] == 2.0 and tl[400] == 0.5
    assert run.column('speed_ref')[299] == 62.83 and run.column('speed_ref')[300] == 30.0
    if name == 'pi':
        assert np.all(np.isnan(run.column('d1_hat')))
    else:
        assert math.isfinite(run.column('d1_hat')[-1])


def test_one_loop_per_kernel_and_period_check():
    motor, limits = MotorParams(), DriveLimits()
    ctrl = make_controller('pi', None, motor, limits, TS)
    assert loop_for(type(ctrl).kernel) is loop_for(type(ctrl).kernel)
    other = make_controller('pi', None, motor, limits, 2 * TS)
    with pytest.raises(ValueError, match='Ts'):
        simulate(SC, other, motor, limits, 0.03)
    assert COL['speed'] == 2 and Measurement(0.0, 0.0, 0.0).omega == 0.0

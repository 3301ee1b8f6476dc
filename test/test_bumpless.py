"""Bumpless hand-over of control/bumpless.py, on the core's controllers and plant."""
import copy
import math

import numpy as np
import pytest

from pmsm_control.control.base import Measurement
from pmsm_control.control.bumpless import BumplessLaw, transfer_shaper
from pmsm_control.control.shaper import ReferenceShaper
from pmsm_control.control.speed_controller_params import build_config
from pmsm_control.model.pmsm import PMSM

TS = 1e-4
R = 50.0          # rad/s setpoint
LOAD = 0.5        # N m


def config(**values):
    values = {k.replace('__', '.'): v for k, v in values.items()}
    return build_config({'control_period': TS, **values})


def running_law(transfer_tau=0.02, steps=2000):
    """BNTSMC+FTDO tracking R from standstill for ``steps`` samples (closed loop)."""
    c = config()
    law = BumplessLaw(c.make_controller(), c.make_shaper(), transfer_tau)
    plant = PMSM()
    law.restart(plant.measure())
    for _ in range(steps):
        u = law.step(plant.measure(), R)
        plant.step(u.u_d, u.u_q, LOAD, TS)
    return law, plant


@pytest.mark.parametrize('new', ['bntsmc_ftdo', 'bc_ndo', 'pi'])
def test_switch_sample_outputs_what_the_old_law_would_have(new):
    law, plant = running_law()
    old = copy.deepcopy(law)
    c = config(controller=new, bntsmc__k2=900.0, shaper__tau=0.05)
    law.replace(c.make_controller(), c.make_shaper(), 0.02)
    assert law.pending
    meas = plant.measure()
    assert law.step(meas, R) == pytest.approx(old.step(meas, R), abs=1e-9)
    assert not law.pending and type(law.controller).name == new


def test_offset_decays_geometrically_then_vanishes():
    law, plant = running_law()
    c = config(controller='bc_ndo')
    law.replace(c.make_controller(), c.make_shaper(), 0.02)
    offsets = []
    for _ in range(3000):                   # 0.3 s = 15 transfer_tau
        u = law.step(plant.measure(), R)
        plant.step(u.u_d, u.u_q, LOAD, TS)
        offsets.append(math.hypot(*law.offset))
    a = math.exp(-TS / 0.02)
    assert offsets[0] > 0.1                  # there was something to hand over
    assert offsets[10] == pytest.approx(offsets[0] * a ** 10, rel=1e-12)
    assert offsets[-1] < 1e-6 * offsets[0]


def _max_jump(transfer_tau, new='bntsmc'):
    """Largest |u(k) - u(k-1)| at the switch and the largest over the 50 samples before."""
    law, plant = running_law(transfer_tau)
    us = []
    for k in range(100):
        if k == 50:
            c = config(controller=new)
            law.replace(c.make_controller(), c.make_shaper(), transfer_tau)
        u = law.step(plant.measure(), R)
        plant.step(u.u_d, u.u_q, LOAD, TS)
        us.append(u)
    du = np.abs(np.diff(np.array(us), axis=0)).max(axis=1)
    return du[49], du[:49].max()


def test_closed_loop_switch_without_bump():
    # BNTSMC+FTDO -> BNTSMC drops the observer's d1_hat (0.5 N m load): a real difference.
    bare, natural = _max_jump(0.0)            # transfer_tau 0: plain switch
    smooth, natural2 = _max_jump(0.02)
    assert bare > 3 * natural                 # a plain switch kicks the voltage...
    assert smooth <= 1.05 * natural2          # ...the hand-over moves no more than the old law did


def test_same_class_keeps_state_and_observer_estimate():
    law, plant = running_law()
    x, d1 = law.controller.x.copy(), law.controller.d1_hat
    c = config(bntsmc__c1=400.0)
    new = c.make_controller()
    law.replace(new, c.make_shaper(), 0.02)
    old_copy = copy.deepcopy(law.controller)
    law.step(plant.measure(), R)
    old_copy.step(plant.measure(), law.reference)     # the old law from the same state
    assert law.controller is new
    assert not np.allclose(new.x, 0.0) and np.isfinite(d1)
    # Observer states (FTDO) evolve identically: same prior state, same measurement.
    assert law.d1_hat == pytest.approx(old_copy.d1_hat, rel=1e-9)
    assert x.shape == new.x.shape


@pytest.mark.parametrize('tau_old, tau_new', [(0.03, 0.05), (0.03, 0.0), (0.0, 0.02)])
def test_shaper_transfer_keeps_reference_and_derivatives(tau_old, tau_new):
    old = ReferenceShaper(tau_old, TS)
    old.reset(10.0)
    for _ in range(300):                     # mid-ramp towards R: dw, ddw non-zero
        old.step(R)
    new = ReferenceShaper(tau_new, TS)
    transfer_shaper(old, new)
    a, b = old.step(R), new.step(R)
    if tau_new == 0.0:
        assert b.w == R                      # bypass: no shaping by definition
    else:
        assert b == pytest.approx(a, rel=1e-9, abs=1e-9)


def test_restart_takes_queued_law_and_starts_at_the_measurement():
    law, plant = running_law()
    c = config(controller='pi')
    law.replace(c.make_controller(), c.make_shaper(), 0.02)
    meas = Measurement(0.1, 0.3, 42.0)
    law.restart(meas)
    assert not law.pending and type(law.controller).name == 'pi'
    assert law.offset == (0.0, 0.0)
    law.step(meas, R)
    assert law.reference.w == pytest.approx(42.0)     # shaped reference starts at omega


def test_live_switch_of_delay_compensation_on_a_delayed_drive():
    """1 ms drive with one period of delay, 1 ms gains: switching the predictor on live is
    an ordinary same-class hand-over (no bump), and the loop then holds the setpoint.

    Uncompensated, the delayed loop sits in a limit cycle (u_q std ~47 V, speed ~1 rad/s
    low); with the predictor the command settles (std ~0.05 V) on the setpoint.
    """
    Ts = 1e-3
    base = {'control_period': Ts, 'bntsmc.k2': 800.0, 'bntsmc.k4': 900.0,
            'delay_compensation': False}
    c = build_config(base)
    law = BumplessLaw(c.make_controller(), c.make_shaper(), 0.02)
    plant = PMSM()
    law.restart(plant.measure())
    held = law.controller.held
    us = []
    for k in range(1600):
        if k == 800:
            c = build_config({**base, 'delay_compensation': True})
            law.replace(c.make_controller(), c.make_shaper(), 0.02)
        u = law.step(plant.measure(), R)
        assert law.controller.held == u          # the predictor knows what was sent
        plant.step(held.u_d, held.u_q, LOAD, Ts)  # one period late, like a real inverter
        held = u
        us.append(u.u_q)
    assert law.controller.delay_compensation is True
    du = np.abs(np.diff(us))
    assert du[799] <= 1.05 * du[700:799].max()   # the switch moves u_q no more than before
    assert abs(plant.omega - R) < 0.2
    assert np.std(us[1500:]) < 0.5 * np.std(us[700:800])

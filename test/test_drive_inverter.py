"""The drive's power stage (model/drive_kernels.py), each effect alone: the dead-time
and device-drop voltage error against the textbook formula, the DC-link ripple, the
modulator's angle; and the plant behind it."""
import dataclasses
import math

import numpy as np
import pytest

from pmsm_control.model import drive
from pmsm_control.model import drive_kernels as dk
from pmsm_control.model.params import DriveLimits, MotorParams
from pmsm_control.model.pmsm import pack_plant, pmsm_step

TWO_PI = 2.0 * math.pi
MOTOR, LIMITS = MotorParams(), DriveLimits()


def profile(**sections):
    return dataclasses.replace(drive.IDEAL, **{name: dataclasses.replace(
        getattr(drive.IDEAL, name), **values) for name, values in sections.items()})


@pytest.mark.parametrize('t_d, drop, f_pwm', [(2e-6, 1.5, 1e4), (4e-6, 0.0, 5e3),
                                              (0.0, 2.0, 1e4)])
def test_mean_dead_time_error_is_the_textbook_vector(t_d, drop, f_pwm):
    """Per pole -(t_d f_pwm V_dc + V_drop) sgn(i) (Mohan et al. 8.6.1); over an
    electrical period of sinusoidal currents its dq mean is (4/pi) of that, against the
    current vector (the fundamental of the six-step error wave)."""
    prof = profile(inverter={'dead_time': t_d, 'device_drop': drop, 'pwm_frequency': f_pwm})
    q = drive.pack_drive(prof, 4, 311.0, 1e-3)
    dv = t_d * f_pwm * 311.0 + drop
    for i_d, i_q in ((0.0, 5.0), (-2.0, 3.0), (1.0, -4.0)):
        th = (np.arange(36_000) + 0.5) * TWO_PI / 36_000
        e = np.array([dk.voltage_error(q, i_d, i_q, math.cos(a), math.sin(a), 311.0)
                      for a in th])
        mean = e.mean(axis=0)
        unit = np.array([i_d, i_q]) / math.hypot(i_d, i_q)
        assert mean @ unit == pytest.approx(-4.0 / math.pi * dv, rel=1e-4)
        assert abs(mean @ np.array([-unit[1], unit[0]])) < 1e-4 * dv
        # at each instant: a pole error of +/-dv per phase, common mode removed
        assert np.max(np.hypot(e[:, 0], e[:, 1])) == pytest.approx(4.0 / 3.0 * dv, rel=1e-6)


def test_the_error_follows_the_current_within_its_band():
    prof = profile(inverter={'dead_time': 2e-6, 'current_band': 0.5})
    q = drive.pack_drive(prof, 4, 311.0, 1e-3)
    # phase a carries i_d at theta_e = 0; b and c carry -i_d/2: all inside the band
    e_small = dk.voltage_error(q, 0.2, 0.0, 1.0, 0.0, 311.0)
    e_half = dk.voltage_error(q, 0.1, 0.0, 1.0, 0.0, 311.0)
    assert e_small[0] == pytest.approx(2.0 * e_half[0]) and e_small[0] < 0.0
    assert dk.voltage_error(q, 0.0, 0.0, 1.0, 0.0, 311.0) == (0.0, 0.0)


def test_dc_link_ripple_and_the_modulators_compensation():
    prof = profile(inverter={'dc_ripple': 0.1, 'dc_ripple_frequency': 100.0,
                             'dc_compensation': 'none'})
    q = drive.pack_drive(prof, 4, 311.0, 1e-3)
    t = np.linspace(0.0, 0.02, 2001)
    v = np.array([dk.link_voltage(q, s) for s in t])
    assert np.ptp(v) == pytest.approx(0.1 * 311.0, rel=1e-4)
    spectrum = np.abs(np.fft.rfft(v - v.mean()))
    assert np.fft.rfftfreq(len(t) - 1, t[1])[np.argmax(spectrum[:-1])] == pytest.approx(100.0, abs=1)
    x = np.zeros(4)
    xq = drive.initial_state(x, q)
    # not compensated: the applied voltage follows the link, V(t)/V_dc of the command
    for s in (0.0025, 0.0075):
        v_d, v_q = dk.applied_voltage(xq, q, x[0], x[1], xq[drive.Q_TH], 10.0, 50.0, s)
        assert (v_d, v_q) == pytest.approx((10.0 * dk.link_voltage(q, s) / 311.0,
                                            50.0 * dk.link_voltage(q, s) / 311.0))
    # sampled: exact at the sampling instant, off by V(t)/V(t_k) later in the period
    q2 = drive.pack_drive(dataclasses.replace(prof, inverter=dataclasses.replace(
        prof.inverter, dc_compensation='sampled')), 4, 311.0, 1e-3)
    xq2 = drive.initial_state(x, q2)
    dk.drive_sample(x, xq2, q2, 2)                # t_k = 2 ms
    assert dk.applied_voltage(xq2, q2, x[0], x[1], xq2[drive.Q_TH], 10.0, 50.0, 2e-3) == pytest.approx((10.0, 50.0))
    ratio = dk.link_voltage(q2, 2.9e-3) / dk.link_voltage(q2, 2e-3)
    assert dk.applied_voltage(xq2, q2, x[0], x[1], xq2[drive.Q_TH], 10.0, 50.0, 2.9e-3)[1] == pytest.approx(50.0 * ratio)


def test_the_modulator_rotates_the_command_by_its_angle_error():
    prof = profile(position={'kind': 'encoder', 'lines': 100})   # coarse: a visible error
    q = drive.pack_drive(prof, 4, 311.0, 1e-3)
    th = 0.004                                   # true angle: 0.63 counts past count 0
    x = np.array([0.0, 0.0, 0.0, th])
    xq = drive.initial_state(x, q)
    dk.drive_sample(x, xq, q, 0)                 # theta_m = 0 (the count), omega_m = 0
    v_d, v_q = dk.applied_voltage(xq, q, x[0], x[1], xq[drive.Q_TH], 0.0, 100.0, 0.0)
    d = 4 * (0.0 - th)                           # n_p (theta_mod - theta)
    assert (v_d, v_q) == pytest.approx((-100.0 * math.sin(d), 100.0 * math.cos(d)), rel=1e-12)


def test_the_plant_behind_an_ideal_power_stage_is_pmsm_step():
    """With only a sensor on (the power stage exact), the drive's RK4 advances the plant
    as pmsm_step does (same substeps; the angle kept unwrapped beside it)."""
    prof = profile(current={'noise': 0.01})
    q = drive.pack_drive(prof, 4, 311.0, 1e-4)
    p = pack_plant(MOTOR, LIMITS)
    x1 = np.array([0.5, 2.0, 30.0, 6.2])
    x2 = x1.copy()
    xq = drive.initial_state(x2, q)
    for k in range(2000):
        pmsm_step(x1, p, 20.0, 60.0, 0.5, 1e-4)
        dk.drive_pieces(x2, p, xq, q, 20.0, 60.0, 0.5, k, 0, 1, 1e-4, math.inf)
    assert np.allclose(x1[:3], x2[:3], rtol=1e-12, atol=1e-12)
    assert abs((x1[3] - x2[3] + math.pi) % TWO_PI - math.pi) < 1e-9

"""The identification's core (pmsm_control/identify): estimators and the run against the
true plant (docs/identify.md).

The run is the pure ``Session`` against ``SimDrive`` in lockstep: motor_sim's own
inverter (model/inverter.py) for the ideal profile, the drive kernels of model/drive.py
for a realistic one, the plant the true motor the session knows nothing of. The
process test of the node over CAN is test_identify_node.py.

- every estimator is exact on data that its model generates;
- ideal drive, nominal motor: every parameter within 2 %;
- plant scales (+-30 % R_s, L, Phi; J x2): the identified values follow the true plant;
- the second motor (IPM, 3 pole pairs, 540 V): within 2 %;
- the realistic servo profile (noise, quantisation, dead time, cogging, friction):
  within the tolerance stated in docs/identify.md, R_s through 9 V of dead-time error;
- bad input and limit breaches: one reason, the drive left disabled.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pmsm_control.config_errors import ConfigError
from pmsm_control.drive_interface import DriveFeedback, DriveState, Fault
from pmsm_control.identify import fits
from pmsm_control.identify.session import (PARAMS, IdentifyOptions, Session, parse_params,
                                           plan_text, needed_tests)
from pmsm_control.identify.simdrive import SimDrive, identify_offline, run_lockstep
from pmsm_control.model.drive import named_profile
from pmsm_control.model.params import DriveLimits, MotorParams, load_motor_file

REPO = Path(__file__).resolve().parents[1]
IPM = REPO / 'config' / 'motors' / 'abb_2p2kw_ipm.yaml'
M, LIM = MotorParams(), DriveLimits()
OPTS = IdentifyOptions(n_p=4, i_max=6.0, speed_max=100.0)
#: the realistic profile's tolerance (docs/identify.md, "Accuracy"), relative
REAL_TOL = {'R_s': 0.05, 'L_d': 0.05, 'L_q': 0.05, 'Phi': 0.05, 'J': 0.05}


def _errors(session, true: MotorParams) -> dict:
    return {k: e.value / getattr(true, k) - 1.0 for k, e in session.result.estimates.items()
            if getattr(true, k)}


def _check_friction(session, true: MotorParams, speed_max: float, coulomb: float = 0.0,
                    tol: float = 0.02, floor: float = 1e-3) -> None:
    """B and T_c together: the friction torque they give at the speed points against the
    true one, within ``tol`` of it or ``floor`` of the test torque n_p Phi i_max."""
    r = session.result
    B, T_c = r.estimates['B'].value, r.extras['T_c'].value
    scale = true.n_p * true.Phi * session.o.i_max
    for f in (0.3, 0.6, 0.9):
        w = f * speed_max
        est, tru = B * w + T_c, true.B * w + coulomb
        assert abs(est - tru) <= max(tol * tru, floor * scale), (w, est, tru)


# -- the estimators on their own models ------------------------------------------------
def test_line_and_resistance_fits_are_exact_on_a_line_and_cancel_the_offset():
    i = np.array([1.0, 2.0, 3.0, 4.0])
    R, u_e = fits.fit_resistance(i, 0.92 * i + 8.9)        # 8.9 V of dead-time error
    assert R.value == pytest.approx(0.92, rel=1e-12) and u_e.value == pytest.approx(8.9)
    with pytest.raises(fits.FitError, match='two or more'):
        fits.fit_resistance([2.0, 2.0], [1.0, 1.0])


def test_first_order_arx_is_exact_for_the_zoh_discretisation_and_finds_the_delay():
    R, L, Ts = 0.92, 3.325e-3, 1e-3
    a = math.exp(-R * Ts / L)
    rng = np.random.default_rng(0)
    u = np.repeat(rng.choice([-1.0, 1.0], 60), 5) + 10.0
    for delay in (0, 1):
        i = np.zeros(len(u))
        for k in range(len(u) - 1):
            uk = u[k - delay] if k >= delay else 0.0
            i[k + 1] = a * i[k] + (1 - a) / R * (uk - 8.0)    # constant inverter error
        fit = fits.fit_rl(i, u, Ts)
        assert fit.delay == delay
        assert fit.L.value == pytest.approx(L, rel=1e-9) and fit.R.value == pytest.approx(R, rel=1e-9)


def test_second_order_io_fit_recovers_L_of_a_current_that_moves_the_rotor():
    """The (i_q, omega) pair of eqs. (1)-(2) sampled exactly (matrix exponential): the
    ARX(2,2) of i on u alone gives L; the one-state ARX does not."""
    R, L, K, J, B, Ts = 0.92, 3.325e-3, 1.28, 2.7e-3, 5e-4, 1e-3
    Ac = np.array([[-R / L, -K / L], [K / J, -B / J]])
    Bc = np.array([1.0 / L, 0.0])
    lam, V = np.linalg.eig(Ac)
    Ad = (V @ np.diag(np.exp(lam * Ts)) @ np.linalg.inv(V)).real
    Bd = np.linalg.solve(Ac, (Ad - np.eye(2)) @ Bc)
    u = np.repeat(np.tile([1.0, -1.0], 20), 4)
    x = np.zeros(2)
    i = []
    for uk in u:
        i.append(x[0])
        x = Ad @ x + Bd * uk
    fit = fits.fit_l_io(np.array(i), u, Ts)
    assert fit.L.value == pytest.approx(L, rel=1e-6)
    assert abs(fits.fit_rl(np.array(i), u, Ts, delays=(0,)).L.value / L - 1.0) > 0.05


def test_flux_friction_and_inertia_fits():
    w = np.array([30.0, 60.0, 90.0])
    i_q = (5e-4 * w + 0.02) / 1.28
    Phi, u_e = fits.fit_flux(w, 4 * 0.32 * w + 0.92 * i_q - 3.0, i_q, 0.92, 4)
    assert Phi.value == pytest.approx(0.32) and u_e.value == pytest.approx(-3.0)
    B, T_c = fits.fit_friction(w, 1.28 * i_q)
    assert B.value == pytest.approx(5e-4) and T_c.value == pytest.approx(0.02)
    t = np.linspace(0.0, 0.2, 201)
    segs = [(t, 30.0 + 200.0 * t, np.full_like(t, (2.7e-3 * 200.0 + 0.02) / 1.28)),
            (t, 70.0 - 200.0 * t, np.full_like(t, (-2.7e-3 * 200.0 + 0.02) / 1.28))]
    J = fits.fit_inertia(segs, 1.28, 0.0, 0.02)
    assert J.value == pytest.approx(2.7e-3, rel=1e-9)


# -- the run against the true plant -------------------------------------------------------
def test_ideal_drive_nominal_motor_every_parameter_within_2_percent():
    s, drive = identify_offline(M, LIM, OPTS)
    assert s.ok, s.result.error
    assert set(s.result.estimates) == set(PARAMS)
    for name, err in _errors(s, M).items():
        assert abs(err) < 0.02, (name, err)
    _check_friction(s, M, OPTS.speed_max)
    # every sigma is a number and the run ends with the drive disabled at standstill
    assert all(math.isfinite(e.sigma) for e in s.result.estimates.values())
    assert drive.drive_state == DriveState.DISABLED
    assert abs(drive.true_state[2]) < 0.05 * OPTS.speed_max


@pytest.mark.parametrize('scales', [dict(R_s=1.3, L=0.7, Phi=1.3, J=2.0),
                                    dict(R_s=0.7, L=1.3, Phi=0.7, J=2.0)],
                         ids=['R+30,L-30,Phi+30,Jx2', 'R-30,L+30,Phi-30,Jx2'])
def test_identified_values_follow_the_true_plant_not_the_nominal_file(scales):
    true = M.scaled(**scales)
    s, _ = identify_offline(true, LIM, OPTS)
    assert s.ok, s.result.error
    for name, err in _errors(s, true).items():
        assert abs(err) < 0.02, (name, err)
    _check_friction(s, true, OPTS.speed_max)


def test_the_ipm_motor_three_pole_pairs_saliency_540V():
    motor, limits = load_motor_file(IPM)
    o = IdentifyOptions(n_p=motor.n_p, i_max=6.0, speed_max=100.0, i_trip=limits.i_trip)
    s, _ = identify_offline(motor, limits, o)
    assert s.ok, s.result.error
    for name, err in _errors(s, motor).items():       # B = 0: checked as friction below
        assert abs(err) < 0.02, (name, err)
    assert s.result.estimates['L_q'].value / s.result.estimates['L_d'].value == \
        pytest.approx(51 / 36, rel=0.02)
    _check_friction(s, motor, o.speed_max)
    assert s.result.facts['V_dc'] == pytest.approx(540.0)


def test_realistic_servo_drive_within_the_stated_tolerance_R_s_through_dead_time():
    profile = named_profile('servo_2500')
    s, _ = identify_offline(M, LIM, OPTS, profile)
    assert s.ok, s.result.error
    for name, err in _errors(s, M).items():
        if name in REAL_TOL:
            assert abs(err) < REAL_TOL[name], (name, err)
    # the inverter's error was there and large, and the slope did not see it
    assert s.result.extras['u_e_d'].value > 5.0
    assert abs(s.result.estimates['R_s'].value / M.R_s - 1.0) < 0.03
    _check_friction(s, M, OPTS.speed_max, coulomb=profile.mechanics.coulomb, tol=0.5,
                    floor=2e-3)


# -- safety and bad input ------------------------------------------------------------------
def test_plan_lists_the_tests_a_subset_needs_and_bad_params_are_refused():
    assert needed_tests(('L_d',)) == ('enable', 'probe', 'L_d')
    assert needed_tests(('J',))[-2:] == ('J', 'stop')
    text = plan_text(OPTS)
    assert 'expected duration' in text and '4.8 A' in text and '90, 60, 30 rad/s' in text
    assert parse_params('R_s, L_q') == ('R_s', 'L_q')
    with pytest.raises(ConfigError, match="unknown parameter 'L_x'"):
        parse_params('R_s,L_x')
    with pytest.raises(ConfigError, match='n_p is given'):
        parse_params('n_p')


@pytest.mark.parametrize('kwargs, what', [
    (dict(i_max=0.0), '--i-max'), (dict(i_max=40.0), '--i-max'), (dict(speed_max=-1.0), '--speed-max'),
    (dict(i_max=20.0, i_trip=15.0), '--i-max'), (dict(n_p=0), '--n-p'),
    (dict(speed_max=math.nan), '--speed-max')])
def test_impossible_limits_are_refused_before_the_drive_is_touched(kwargs, what):
    base = dict(n_p=4, i_max=6.0, speed_max=100.0)
    with pytest.raises(ConfigError) as exc:
        Session(IdentifyOptions(**{**base, **kwargs}))
    assert exc.value.key == what


def test_a_faulted_drive_is_bad_input_and_is_only_ever_sent_disable():
    s = Session(OPTS)
    fb = DriveFeedback(7, 0.0, 0.0, 0.0, 0.0, 0.0, 311.0, DriveState.FAULT, Fault.OVERCURRENT)
    for k in range(3):
        cmd = s.update(fb._replace(seq=7 + k), 0.0)
        assert not cmd.enable and cmd.u_d == cmd.u_q == 0.0
    assert s.done and s.result.bad_input
    assert s.result.error == 'drive: in FAULT (overcurrent): clear it first (drive_bridge ~/clear_faults)'


def test_a_limit_breach_aborts_and_disables_the_drive():
    """A speed limit the test's own speed points reach first... no: a plant whose
    current runs away from the probe's model (R_s 5x lower than the ramp saw) and a
    limit breach mid-run; either way the drive ends disabled with the reason."""
    s = Session(IdentifyOptions(n_p=4, i_max=6.0, speed_max=100.0))
    drive = SimDrive(M, LIM)
    n = run_lockstep(drive, s.update, lambda: s.done or s.test == 'L_q', 20000)
    assert n > 0 and not s.done
    drive.inv.set_motor(M.scaled(R_s=0.1))           # the plant changes under the test
    run_lockstep(drive, s.update, lambda: s.done, 20000)
    assert s.done and not s.ok and not s.result.bad_input
    assert 'above the limit 6 A' in s.result.error, s.result.error
    assert drive.drive_state == DriveState.DISABLED


def test_stale_state_aborts_and_the_answer_is_a_disable():
    t = [0.0]
    s = Session(OPTS, monotonic=lambda: t[0])
    drive = SimDrive(M, LIM)
    run_lockstep(drive, s.update, lambda: s.test == 'L_d', 20000)
    t[0] += 1.0
    cmd = s.check_stale(0.25, 0.0)
    assert cmd is not None and not cmd.enable and s.done
    assert 'stale' in s.result.error
    fb = drive.feedback()
    assert not s.update(fb, 0.0).enable


def test_a_resent_sample_gets_the_same_answer_and_advances_nothing():
    s = Session(OPTS)
    drive = SimDrive(M, LIM)
    run_lockstep(drive, s.update, lambda: s.test == 'probe' and len(s._rec) > 100, 20000)
    fb = drive.feedback()
    a = s.update(fb, 0.0)
    n = len(s._rec)
    assert s.update(fb, 0.0) == a and len(s._rec) == n


# -- the whole path (issue: identify -> motor file -> design -> scenario) ------------------
def test_end_to_end_unknown_plant_identified_designed_and_as_good_as_the_true_parameters(tmp_path):
    """A plant the controller does not know (R_s +30 %, L -30 %, Phi +30 %, J x2 on the
    paper's motor) -> identify -> the motor file -> design's gains -> load_step_600
    (3 N m on and off at 600 r/min, 1 ms) with BNTSMC+FTDO, beside the same scenario
    with gains designed from the true parameters: status ok, load dip within 10 %."""
    from identify_helpers import load_dip
    from pmsm_control.identify.outputs import identified_motor, motor_yaml

    true = M.scaled(R_s=1.3, L=0.7, Phi=1.3, J=2.0)
    s, _ = identify_offline(true, LIM, OPTS)
    assert s.ok, s.result.error
    motor, limits, src = identified_motor(s.result, 4, (M, LIM), OPTS.i_max)
    path = tmp_path / 'motor.yaml'
    path.write_text(motor_yaml(motor, limits, src, ['identified']))
    motor, limits = load_motor_file(path)              # the file, as design reads it
    st_true, dip_true = load_dip(true, true, limits)
    st_id, dip_id = load_dip(true, motor, limits)
    assert st_true == 'ok' and st_id == 'ok'
    print(f'load dip: true parameters {dip_true:.2f} r/min, identified {dip_id:.2f} r/min')
    assert abs(dip_id - dip_true) <= 0.10 * dip_true, (dip_id, dip_true)

"""The design rules, the stability certificate and the ``design`` executable (pmsm_control/design).

- the shipped defaults are what the rules give for the paper's motor at 1 ms;
- the rules scale with the period and the delay as documented (docs/design.md);
- the FTDO's convergence follows its homogeneity, with the gamma the L1 rule uses;
- the certificate agrees with the simulator on a grid (stable -> the simulation does
  not diverge; unstable -> it does), the paper's known failures at 1 ms included;
- ``design`` writes files the rest of the package accepts, and rejects bad input
  with one line and exit 2, leaving nothing behind.
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from plant_loop import PAPER
from pmsm_control.control.ftdo import FTDOGains, ftdo_update
from pmsm_control.control.registry import ALL_SECTIONS, load_gains_file, make_controller
from pmsm_control.design import certificate as cert
from pmsm_control.design.rules import (FTDO_GAMMA, FTDO_LAMBDA, DesignRules, bandwidths,
                                       design_gains)
from pmsm_control.experiments.scenario import parse_scenarios
from pmsm_control.experiments.simulate import simulate, trace_status
from pmsm_control.model.params import DriveLimits, MotorParams, load_motor_file

REPO = Path(__file__).resolve().parents[1]
M, LIM = MotorParams(), DriveLimits()
IPM = REPO / 'config' / 'motors' / 'abb_2p2kw_ipm.yaml'
LAWS = ('pi', 'bc_ndo', 'ntsmc_do', 'bntsmc', 'bntsmc_ftdo')


def test_shipped_defaults_are_the_rules_for_the_papers_motor_at_1ms():
    designed = design_gains(M, LIM, 1e-3, 0)
    shipped = load_gains_file(REPO / 'config' / 'controllers.yaml')
    for section, cls in ALL_SECTIONS.items():
        assert designed[section] == cls(), section            # dataclass defaults
        assert shipped[section] == cls(), section             # config/controllers.yaml


def test_rules_follow_the_period_and_the_delay():
    b1 = bandwidths(M, LIM, 1e-3, 0)
    assert b1.alpha_c == pytest.approx(0.4 / 0.5e-3)          # R2: kappa_c / T_eff
    assert b1.alpha_s == pytest.approx(b1.alpha_c / 10)       # R3
    assert b1.omega_o == pytest.approx(3 * b1.alpha_s)        # R4
    assert bandwidths(M, LIM, 1e-4, 0).alpha_c == pytest.approx(10 * b1.alpha_c)
    # a compensated delay is designed as none; an uncompensated one as 1.5 periods
    assert bandwidths(M, LIM, 1e-3, 1).alpha_c == pytest.approx(b1.alpha_c)
    assert bandwidths(M, LIM, 1e-3, 1, compensation=False).alpha_c == pytest.approx(b1.alpha_c / 3)
    g = design_gains(M, LIM, 1e-3, 0, digits=None)
    assert g['pi'].current_kp == pytest.approx(b1.alpha_c * M.L_q)       # IMC
    assert g['pi'].current_ki == pytest.approx(b1.alpha_c * M.R_s)
    assert g['bntsmc'].k2 == g['bntsmc'].k4 == pytest.approx(b1.alpha_c)
    assert g['bntsmc'].c1 == g['bc_ndo'].c1 == pytest.approx(b1.alpha_s)
    # the surface-rate cap: (k2 + beta1 (K i_max)^(p/q - 1)) Ts <= 1.2 (design/rules.py)
    K = M.n_p * M.Phi / M.J
    b = g['bntsmc']
    assert (b.k2 + b.beta1 * (K * LIM.i_max) ** 0.4) * 1e-3 <= 1.2 + 1e-9
    assert (b.k4 + b.beta2 * LIM.i_max ** 0.4) * 1e-3 <= 1.2 + 1e-9
    # the FTDO's L1: the convergence target, capped by the Euler chatter at 1 ms and
    # at 0.1 ms by the first injection's equivalent gain at D/10 (<= 1/Ts)
    assert g['ftdo'].L1 == pytest.approx(8 * 0.01 / (FTDO_LAMBDA[0] * 1e-3) ** 3)
    b4 = bandwidths(M, LIM, 1e-4, 0)
    L1 = design_gains(M, LIM, 1e-4, 0, digits=None)['ftdo'].L1
    assert L1 < b4.D * (FTDO_GAMMA * b4.omega_o / 3) ** 2
    l0 = FTDO_LAMBDA[0] * L1 ** (1 / 3)
    A1 = 0.1 * b4.D
    A0 = (A1 / l0) ** 1.5
    assert l0 * cert.describing_gain(2 / 3, A0) * 1e-4 == pytest.approx(1.0)


@pytest.mark.parametrize('D, L1', [(100.0, 1e3), (1000.0, 1e4)])
def test_ftdo_convergence_time_is_gamma_sqrt_d_over_l1(D, L1):
    """Homogeneity of eq. (20): after a step D of d1, z1 is within 5 % of it after
    gamma sqrt(D / L1), whatever D and L1 (the FTDO_GAMMA of the L1 rule)."""
    g = FTDOGains(L1=L1)
    l0, l1, l2 = g.injection_gains()
    T = FTDO_GAMMA * math.sqrt(D / L1)
    h = T / 2000.0                        # continuous-time-like: 2000 steps in T
    z0 = z1 = z2 = x1 = 0.0
    last_out = 0
    for k in range(6000):
        z0, z1, z2 = ftdo_update(z0, z1, z2, x1, 0.0, l0, l1, l2, h)
        x1 += h * D
        if abs(z1 - D) > 0.05 * D:
            last_out = k + 1
    assert last_out * h == pytest.approx(T, rel=0.03)


def test_describing_gain():
    assert cert.describing_gain(1.0, 3.7) == pytest.approx(1.0)
    assert cert.describing_gain(0.0, 2.0) == pytest.approx(4 / (math.pi * 2.0))   # relay
    # |e|^a sgn(e) at amplitude A: first harmonic by quadrature
    a, A = 2 / 3, 0.3
    th = np.linspace(0, 2 * np.pi, 200001)[:-1]
    y = np.sign(np.sin(th)) * np.abs(A * np.sin(th)) ** a
    first = 2 * np.mean(y * np.sin(th)) / A
    assert cert.describing_gain(a, A) == pytest.approx(first, rel=1e-6)


def _sim_status(law, gains, Ts, delay, comp, plant):
    """The issue's reproduction: 600 r/min under 0.5 N m, +1 N m from 0.6 s to 0.9 s."""
    sc = parse_scenarios({'defaults': {'control_period': Ts, 'duration': 1.2,
                                       'computation_delay': delay},
                          'scenarios': [{'name': 'x', 'speed_ref': [[0, 62.831853]],
                                         'load_torque': [[0, 0.5], [0.6, 1.5], [0.9, 0.5]],
                                         'plant': plant}]})[0]
    run = simulate(sc, make_controller(law, gains, M, LIM, Ts, comp), M, LIM, 0.03)
    return trace_status(run.trace, LIM).status


POINTS = [cert.OperatingPoint(62.831853, 0.5), cert.OperatingPoint(62.831853, 1.5)]

# (gain set, Ts, delay, compensation, plant, law): what the certificate and the simulator
# say; the paper's gains at 1 ms are the issue's reproduction, the shipped gains the
# box corners the defaults must hold
GRID = [(gs, 1e-3, d, c, plant, law)
        for gs in ('paper', 'shipped') for d, c in ((0, False), (1, True))
        for plant in ({}, {'L': 0.7}, {'R_s': 0.7, 'L': 0.7, 'Phi': 0.7, 'J': 2.0})
        for law in LAWS]


def test_certificate_agrees_with_the_simulator_on_a_grid():
    """Certified -> the simulation does not diverge or trip; not certified -> it does.
    Disagreements are listed; the stable->diverged kind must not occur, and the
    reverse kind (a local instability that ends in a bounded limit cycle) is rare."""
    agree, stable_but_failed, unstable_but_ran = 0, [], []
    for gs, Ts, d, comp, plant, law in GRID:
        gains = PAPER if gs == 'paper' else None
        c = cert.certify(law, gains, M, LIM, Ts, d, comp, plants=[plant], points=POINTS)
        status = _sim_status(law, gains, Ts, d, comp, plant)
        failed = status in ('diverged', 'tripped')
        case = (gs, d, cert.plant_label(plant), law, round(c.rho_max, 4), status)
        if c.stable and failed:
            stable_but_failed.append(case)
        elif not c.stable and not failed:
            unstable_but_ran.append(case)
        else:
            agree += 1
    assert stable_but_failed == []
    assert len(unstable_but_ran) <= 0.1 * len(GRID), unstable_but_ran
    assert agree >= 0.9 * len(GRID)


def test_the_issues_reproduction_is_certified_unstable():
    """Paper gains at 1 ms: PI and NTSMC+DO unstable on the nominal plant, all five with
    the plant's L 30 % low (the issue's measurement), BC+NDO nominal stable."""
    def rho(law, plant):
        return cert.certify(law, PAPER, M, LIM, 1e-3, 0, False, plants=[plant],
                            points=POINTS).rho_max
    assert rho('pi', {}) > 1 and rho('ntsmc_do', {}) > 1 and rho('bc_ndo', {}) < 1
    for law in LAWS:
        assert rho(law, {'L': 0.7}) > 1, law


def test_box_scale_grows_and_the_box_itself_is_certified():
    plants = cert.box_plants(1.0)
    assert len(plants) == 17 and plants[0] == {}
    assert {p['J'] for p in plants[1:]} == {0.5, 2.0}
    grown = cert.box_plants(1.5)
    assert sorted({p['L'] for p in grown[1:]}) == pytest.approx([0.55, 1.45])
    assert sorted({p['J'] for p in grown[1:]}) == pytest.approx([2 ** -1.5, 2 ** 1.5])
    s = cert.box_scale('bc_ndo', None, M, LIM, 1e-3, 0, False, upper=2.0, iterations=2,
                       points=POINTS[:1])
    assert 1.0 <= s <= 2.0


# --- the design executable -------------------------------------------------------------
def design(*args, env=None):
    return subprocess.run([sys.executable, '-m', 'pmsm_control.design.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=300, cwd=REPO,
                          env=env)


@pytest.fixture
def pyenv():
    import os
    return dict(os.environ, PYTHONPATH=str(REPO))


def test_design_writes_gains_params_and_report_for_a_second_motor(tmp_path, pyenv):
    """Any motor from its file alone: the 2.2 kW IPM machine (3 pole pairs, 11-15 x the
    inductance, 540 V) gets certified gains, a gains file and a params file."""
    out = tmp_path / 'd'
    r = design('--motor', IPM, '--period', '1e-3', '--laws', 'bc_ndo,bntsmc_ftdo', '--out', out,
               env=pyenv)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ['controllers.yaml', 'design.json',
                                                    'design.md', 'speed_controller.yaml']
    gains = load_gains_file(out / 'controllers.yaml')
    motor, limits = load_motor_file(IPM)
    assert gains == design_gains(motor, limits, 1e-3, 0)
    import json
    doc = json.loads((out / 'design.json').read_text())
    assert doc['certificate']['bntsmc_ftdo']['stable'] is True
    assert doc['certificate']['bc_ndo']['stable'] is True
    assert 'certified' in r.stderr
    from pmsm_control.control.speed_controller_params import build_config, load_params_file
    cfg = build_config(load_params_file(out / 'speed_controller.yaml'))
    assert cfg.motor == motor and cfg.limits == limits
    assert cfg.gains['bntsmc'] == gains['bntsmc'] and cfg.loop.control_period == 1e-3
    assert cfg.loop.delay_compensation == 'false'


def test_design_with_delay_sets_the_predictor_in_the_params_file(tmp_path, pyenv):
    out = tmp_path / 'd'
    r = design('--motor', REPO / 'config' / 'motor.yaml', '--delay', '1', '--no-certify',
               '--out', out, env=pyenv)
    assert r.returncode == 0, r.stderr
    from pmsm_control.control.speed_controller_params import load_params_file
    assert load_params_file(out / 'speed_controller.yaml')['delay_compensation'] is True


@pytest.mark.parametrize('args, what', [
    (['--laws', 'pi,foo'], '--laws'),
    (['--period', '0'], '--period'),
    (['--period', 'nan'], '--period'),
    (['--delay', '2'], '--delay'),
])
def test_design_bad_options_one_line_exit_2_no_output(tmp_path, pyenv, args, what):
    out = tmp_path / 'd'
    r = design('--motor', REPO / 'config' / 'motor.yaml', '--out', out, *args, env=pyenv)
    assert r.returncode == 2
    assert r.stderr.count('\n') == 1 and r.stderr.startswith('error: ') and what in r.stderr
    assert not out.exists()


COMPLETE = (REPO / 'config' / 'motor.yaml').read_text()


@pytest.mark.parametrize('change, key', [
    (('R_s: 0.92', 'R_s: -1.0'), 'motor.R_s'),
    (('L_q: 3.325e-3', 'L_q: 0.0'), 'motor.L_q'),
    (('n_p: 4', 'n_p: 2.5'), 'motor.n_p'),
    (('Phi: 0.32', 'Phi: .nan'), 'motor.Phi'),
    (('i_max: 10.0', 'i_max: 20.0'), 'limits.i_trip'),
    (('R_s: 0.92', 'R_s: [1]'), 'motor.R_s'),
    (('  J: 0.0027', '  # J missing'), 'motor.J'),
    (('motor:', 'motors:'), 'motor'),
])
def test_design_bad_motor_file_one_line_exit_2_no_output(tmp_path, pyenv, change, key):
    """A motor file with a missing or non-physical value: one line naming it, exit 2."""
    assert change[0] in COMPLETE
    f = tmp_path / 'm.yaml'
    f.write_text(COMPLETE.replace(change[0], change[1], 1))
    out = tmp_path / 'd'
    r = design('--motor', f, '--out', out, env=pyenv)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith('error: ') and f'{key}' in r.stderr and r.stderr.count('\n') == 1
    assert not out.exists()


def test_design_missing_motor_file(tmp_path, pyenv):
    r = design('--motor', tmp_path / 'none.yaml', env=pyenv)
    assert r.returncode == 2 and 'no such file' in r.stderr


def test_rules_reject_bad_knobs():
    from pmsm_control.config_errors import ConfigError
    with pytest.raises(ConfigError) as e:
        design_gains(M, LIM, 1e-3, 0, DesignRules(kappa_c=2.0))
    assert e.value.key == 'rules.kappa_c'
    with pytest.raises(ConfigError) as e:
        design_gains(M, LIM, 1e-3, 0, DesignRules(p=6))
    assert e.value.key == 'rules.p'
    with pytest.raises(ConfigError) as e:
        bandwidths(M, LIM, 1e-3, 2)
    assert e.value.key == 'delay'


def test_second_motor_end_to_end_through_the_installed_executables(ros_env, tmp_path):
    """design -> gains and params files -> experiment (expect: ok) -> closed_loop over CAN
    with the real nodes, for the IPM machine, without a line of code for it."""
    import json
    from conftest import executable

    def run(name, *args, timeout=600):
        return subprocess.run([str(executable(name)), *map(str, args)], env=ros_env,
                              capture_output=True, text=True, timeout=timeout)

    gains = tmp_path / 'ipm'
    r = run('design', '--motor', IPM, '--period', '1e-3', '--no-certify', '--out', gains)
    assert r.returncode == 0, r.stderr
    scen = REPO / 'config' / 'scenarios' / 'ipm_2p2kw.yaml'
    r = run('experiment', '--motor', IPM, '--gains', gains / 'controllers.yaml', '--scenarios', scen,
            '--controllers', 'pi,bc_ndo,ntsmc_do,bntsmc_ftdo', '--json', tmp_path / 'e.json')
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]      # every run expect: ok
    runs = json.loads((tmp_path / 'e.json').read_text())['runs']
    assert len(runs) == 12 and {x['status'] for x in runs} == {'ok'}
    out = tmp_path / 'loop'
    r = run('closed_loop', '--motor', IPM, '--gains', gains / 'controllers.yaml', '--scenarios', scen,
            '--scenario', 'load_step_1000', '--out', out, '--no-record', '--stall-timeout', '120')
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((out / 'report.json').read_text())
    assert doc['status']['closed_loop']['status'] == 'ok', doc['status']
    assert doc['comparison']['speed_rms'] < 0.05, doc['comparison']

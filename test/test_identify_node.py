"""The installed ``identify`` against motor_sim over CAN, through drive_bridge, in lockstep.

drive_stack composes drive_bridge and motor_sim (python-can's virtual bus) in one
process; identify is a process of its own on /drive/state and /drive/command, as it
would be on a real inverter. The plant is motor_sim's with its plant scales, which
identify does not know:

- the identified file follows the true plant within 2 % and ``--then-design`` makes
  gains from it, with which load_step_600 on the true plant dips within 10 % of the
  dip with gains from the true parameters (status ok); the drive ends disabled
  (motor_sim's own figures at exit);
- motor_sim behind the servo_2500 drive profile: within the realistic tolerance;
- a drive that trips mid-run: the abort's reason, exit 1; run again on the latched
  fault: ``error: drive: in FAULT ...``, exit 2; the drive stays off;
- no drive, impossible limits, an unknown parameter: one line, exit 2.
"""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from conftest import executable
from identify_helpers import load_dip
from pmsm_control.control.registry import load_gains_file
from pmsm_control.model.params import MotorParams, load_motor_file

REPO = Path(__file__).resolve().parents[1]
SCALES = dict(R_s=1.3, L=0.7, Phi=0.7, J=2.0)   # Phi +30 %: design refuses the default speed_limit


def stack_params(tmp_path: Path, channel: str, **motor_sim) -> Path:
    ms = {'interface': 'virtual', 'channel': channel, 'mode': 'lockstep',
          'motor_file': str(REPO / 'config' / 'motor.yaml'),
          'stats_file': str(tmp_path / f'{channel}_stats.json'), **motor_sim}
    br = {'interface': 'virtual', 'channel': channel, 'command_timeout': 1.0,
          'feedback_timeout': 1.0}
    lines = []
    for node, values in (('motor_sim', ms), ('drive_bridge', br)):
        lines += [f'{node}:', '  ros__parameters:']
        lines += [f'    {k}: {json.dumps(v)}' for k, v in values.items()]
    path = tmp_path / f'{channel}.yaml'
    path.write_text('\n'.join(lines) + '\n')
    return path


def identify(ros_env, *args, timeout=600.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(executable('identify')), *args], env=ros_env, timeout=timeout,
                          capture_output=True, text=True)


def stats(tmp_path: Path, channel: str) -> dict:
    return json.loads((tmp_path / f'{channel}_stats.json').read_text())


def test_identify_through_the_bridge_follows_the_true_plant_and_designs(spawn, ros_env, tmp_path):
    scales = {f'plant.{k}_scale': v for k, v in SCALES.items()}
    stack = spawn('drive_stack', '--nodes', 'drive_bridge,motor_sim', '--ros-args',
                  '--params-file', str(stack_params(tmp_path, 'idok', **scales)))
    out = tmp_path / 'id'
    r = identify(ros_env, '--n-p', '4', '--i-max', '6', '--speed-max', '100', '--out', str(out),
                 '--state-timeout', '5', '--drive-timeout', '90', '--then-design')
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert '[9/9] done' in r.stdout and '[3/9] L_d' in r.stdout      # the progress display
    true = MotorParams().scaled(**SCALES)
    motor, limits = load_motor_file(out / 'motor.yaml')
    for name in ('R_s', 'L_d', 'L_q', 'Phi', 'J'):
        assert getattr(motor, name) == pytest.approx(getattr(true, name), rel=0.02), name
    assert abs(motor.B - true.B) * 100.0 < 0.02 * true.B * 100.0 + 1e-3
    assert limits.V_dc == pytest.approx(311.0, rel=1e-3)
    text = (out / 'motor.yaml').read_text()
    assert 'R_s: d-axis DC levels' in text and '+-' in text
    report = json.loads((out / 'report.json').read_text())
    assert report['ok'] and report['estimates']['J']['sigma'] > 0.0
    assert (out / 'report.md').exists()
    # --then-design: design's gains file, and the scenario on the true plant with it (the
    # whole path of the issue: motor_sim's unknown plant -> identify -> design -> run)
    gains = load_gains_file(out / 'design' / 'controllers.yaml')
    st_id, dip_id = load_dip(true, motor, limits, gains)
    st_true, dip_true = load_dip(true, true, limits)
    assert st_id == st_true == 'ok'
    assert abs(dip_id - dip_true) <= 0.10 * dip_true, (dip_id, dip_true)
    assert stack.stop() == 0
    s = stats(tmp_path, 'idok')
    assert s['state'] == 'DISABLED' and s['trips'] == 0, s


def test_identify_through_motor_sim_behind_the_servo_drive(spawn, ros_env, tmp_path):
    """motor_sim behind servo_2500 (encoder, M/T speed, noisy Hall sensors on a 12-bit ADC,
    2 us dead time, cogging, Coulomb friction), over CAN: within the realistic tolerance
    of docs/identify.md, R_s through the dead-time error."""
    stack = spawn('drive_stack', '--nodes', 'drive_bridge,motor_sim', '--ros-args',
                  '--params-file', str(stack_params(tmp_path, 'idreal',
                                                    **{'drive.profile': 'servo_2500'})))
    out = tmp_path / 'real'
    r = identify(ros_env, '--n-p', '4', '--i-max', '6', '--speed-max', '100', '--out', str(out),
                 '--state-timeout', '5', '--drive-timeout', '90')
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    motor, _ = load_motor_file(out / 'motor.yaml')
    true = MotorParams()
    for name in ('R_s', 'L_d', 'L_q', 'Phi', 'J'):
        assert getattr(motor, name) == pytest.approx(getattr(true, name), rel=0.05), name
    assert motor.R_s == pytest.approx(true.R_s, rel=0.03)
    report = json.loads((out / 'report.json').read_text())
    assert report['extras']['u_e_d']['value'] > 5.0          # the dead-time error was there
    assert stack.stop() == 0
    assert stats(tmp_path, 'idreal')['state'] == 'DISABLED'


def test_a_trip_mid_run_aborts_and_a_faulted_drive_is_refused(spawn, ros_env, tmp_path):
    stack = spawn('drive_stack', '--nodes', 'drive_bridge,motor_sim', '--ros-args',
                  '--params-file', str(stack_params(tmp_path, 'idtrip', i_trip=1.0)))
    r = identify(ros_env, '--n-p', '4', '--i-max', '6', '--speed-max', '100', '--out',
                 str(tmp_path / 'a'), '--state-timeout', '5', '--drive-timeout', '90')
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    assert 'error: probe: drive fault (overcurrent)' in r.stderr
    r = identify(ros_env, '--n-p', '4', '--i-max', '6', '--speed-max', '100', '--out',
                 str(tmp_path / 'b'), '--drive-timeout', '30')
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1] == \
        'error: drive: in FAULT (overcurrent): clear it first (drive_bridge ~/clear_faults)'
    assert stack.stop() == 0
    s = stats(tmp_path, 'idtrip')
    assert s['state'] == 'FAULT' and s['trips'] == 1, s        # gates off, never re-enabled


@pytest.mark.parametrize('args, line', [
    (['--i-max', '40'], 'error: --i-max: 40 A is beyond what the drive protocol carries'),
    (['--i-max', '6', '--motor', str(REPO / 'config' / 'motor.yaml'), '--i-max', '16'],
     "error: --i-max: 16 A is not below the drive's trip level 15 A"),
    (['--speed-max', '0'], 'error: --speed-max: must be > 0'),
    (['--params', 'R_s,L_x'], "error: --params: unknown parameter 'L_x'"),
])
def test_bad_input_is_one_line_and_exit_2_before_any_drive_is_touched(ros_env, args, line):
    base = ['--n-p', '4', '--i-max', '6', '--speed-max', '100']
    r = identify(ros_env, *base, *args, timeout=120.0)
    assert r.returncode == 2 and r.stderr.strip().startswith(line), r.stderr


def test_no_drive_is_bad_input(ros_env, tmp_path):
    t0 = time.monotonic()
    r = identify(ros_env, '--n-p', '4', '--i-max', '6', '--speed-max', '100', '--out',
                 str(tmp_path / 'x'), '--drive-timeout', '2', timeout=120.0)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1] == ('error: drive: no /drive/state within 2 s (is '
                                                 'drive_bridge running and the drive connected?)')
    assert time.monotonic() - t0 < 110.0


def test_dry_run_prints_the_plan_and_touches_nothing(ros_env, tmp_path):
    r = identify(ros_env, '--n-p', '4', '--i-max', '6', '--speed-max', '100', '--dry-run',
                 '--params', 'R_s,L_d', '--out', str(tmp_path / 'dry'), timeout=120.0)
    assert r.returncode == 0, r.stderr
    assert '| R_s |' in r.stdout and '| accel |' not in r.stdout and 'expected duration' in r.stdout
    assert not (tmp_path / 'dry').exists()

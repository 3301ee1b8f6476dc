"""closed_loop --axes 2: two complete loops in /axis0 and /axis1 on one CAN bus.

One python-can-remote bus; per axis a drive_stack (motor_sim, drive_bridge,
speed_controller in the axis's namespace, its own CAN node ID) and a recorder.
Axis 0 runs load_step_600 (600 r/min, 3 N m), axis 1 load_step_300 (300 r/min,
1.5 N m at other times). Both are lockstep, so a loop undisturbed by its neighbour
gives exactly the trace it gives alone: axis 0 alone on the same kind of bus
(``--axes 1 --bus remote``) is the reference, and axis 0's trace must equal it bit
for bit beside a running axis 1 and beside an axis 1 killed (SIGKILL of its
drive_stack) in the middle of the run. Bad input: two axes with one node ID.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import executable
from pmsm_control.logs.series import read_log
from test_closed_loop import alive, children_of, run_closed_loop


def trace(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=',', names=True)


@pytest.fixture(scope='module')
def alone(tmp_path_factory):
    """Axis 0's scenario alone on a python-can-remote bus: the reference trace."""
    from pmsm_control.bringup.processes import child_env
    out = tmp_path_factory.mktemp('alone') / 'run'
    env = child_env({'ROS_LOG_DIR': str(out.parent / 'ros_log')})
    r = run_closed_loop(env, '--axes', '1', '--bus', 'remote', '--scenario', 'load_step_600',
                        '--no-record', '--out', str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    return trace(out / 'trace.csv')


def test_two_axes_run_record_and_report_and_axis0_is_as_alone(ros_env, tmp_path, alone):
    out = tmp_path / 'run'
    r = run_closed_loop(ros_env, '--axes', '2', '--out', str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / 'report.json').read_text())['axes']
    assert [(a['namespace'], a['node_id'], a['scenario'], a['status']) for a in summary] == \
        [('/axis0', 0, 'load_step_600', 'ok'), ('/axis1', 1, 'load_step_300', 'ok')]
    refs = {}
    for i, a in enumerate(summary):
        doc = json.loads((out / f'axis{i}' / 'report.json').read_text())
        assert doc['namespace'] == f'/axis{i}' and doc['bus'] == 'remote'
        assert doc['drive_disabled_at_end'] and doc['comparison']['speed_rms'] < 0.05
        tr = trace(out / f'axis{i}' / 'trace.csv')
        refs[i] = sorted(set(tr['speed_ref']))
        # each axis recorded its own namespace (and the shared /diagnostics)
        topics = set(read_log(out / f'axis{i}' / 'log').series)
        other = f'/axis{1 - i}/'
        assert f'/axis{i}/speed' in topics and f'/axis{i}/drive/state' in topics, topics
        assert not any(t.startswith(other) for t in topics), topics
        # /clock is one per graph: two axes' sample clocks would interleave on it, so
        # several axes run on the wall clock (docs/closed_loop.md)
        assert '/clock' not in topics, topics
    assert refs[0] != refs[1]                    # different setpoints
    a0 = trace(out / 'axis0' / 'trace.csv')
    for name in alone.dtype.names:
        assert np.array_equal(a0[name], alone[name]), name


def test_killed_axis_leaves_the_other_running_and_undisturbed(ros_env, tmp_path, alone):
    out = tmp_path / 'run'
    proc = subprocess.Popen([str(executable('closed_loop')), '--axes', '2', '--no-record',
                             '--out', str(out)], env=ros_env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    seen = set()
    try:
        for line in proc.stdout:                 # '/axis1: nodes up, running ...'
            if line.startswith('/axis1: nodes up'):
                break
        victim = None
        for pid in children_of(proc.pid):
            seen.add(pid)
            cmd = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
            if any(c.endswith(b'/axis1/params/drive_stack.yaml') for c in cmd):
                victim = pid
        assert victim is not None, 'axis 1 drive_stack not found'
        time.sleep(0.3)                          # into axis 1's run
        os.kill(victim, signal.SIGKILL)
        rest, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 2, err[-3000:]
    errors = [ln for ln in err.splitlines() if ln.startswith('error:')]
    assert len(errors) == 1 and errors[0].startswith('error: /axis1: ') and \
        'drive_stack exited with code -9' in errors[0], err[-3000:]
    summary = json.loads((out / 'report.json').read_text())['axes']
    assert summary[0]['status'] == 'ok' and summary[1]['status'] == 'failed', summary
    assert 'drive_stack' in summary[1]['reason']
    a0 = trace(out / 'axis0' / 'trace.csv')
    for name in alone.dtype.names:
        assert np.array_equal(a0[name], alone[name]), name
    assert not (out / 'axis1' / 'trace.csv').exists()
    seen.update(children_of(proc.pid))
    assert not [p for p in seen if alive(p)], 'processes left behind'


@pytest.mark.parametrize('args, message', [
    (('--axes', '2', '--node-ids', '1,1'),
     '--node-ids: /axis0 and /axis1 both have node ID 1 on one CAN bus'),
    (('--axes', '2', '--node-ids', '0,8'), '--node-ids: /axis1: node ID 8 outside 0..7'),
    (('--axes', '2', '--bus', 'virtual'), '--bus: virtual is'),
    (('--axes', '2', '--scenario', 'a,b,c'), '--scenario: one scenario name, or one per axis'),
    (('--axes', '0',), '--axes: must be 1..8'),
])
def test_bad_axes_are_one_line_exit_2_and_nothing_runs(ros_env, tmp_path, args, message):
    out = tmp_path / 'run'
    r = run_closed_loop(ros_env, *args, '--out', str(out), timeout=120)
    assert r.returncode == 2
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith('error:')]
    assert len(errors) == 1 and message in errors[0], r.stderr
    assert not out.exists()

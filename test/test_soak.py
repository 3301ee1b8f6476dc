"""soak: bad input, the schedule, the invariant checker on traces that break each
invariant, and two real runs of the installed executable: a seeded 60 s soak with
every fault kind that must hold every invariant that does not depend on the
machine's timing (docs/soak.md), and a run with the watchdogs switched off whose
violation the checker must find."""
from __future__ import annotations

import json
import warnings
import subprocess

import numpy as np
import pytest

from pmsm_control.bringup.processes import child_env, executable_dir
from pmsm_control.soak.invariants import COLS, Events, Loss, Spec, check
from pmsm_control.soak.schedule import KINDS, Settings, make_plan

LOGIC = ('no_command_after_disable', 'liveness', 'logs', 'parameters')
SPEC = Spec(Ts=0.002, i_trip=15.0, command_timeout=0.04, inverter_watchdog=0.08, band=6.0,
            hold=0.2, recovery=5.0, restart_recovery=20.0, chunk_interval=0.25)


def soak(*args, timeout=600):
    exe = executable_dir() / 'soak'
    return subprocess.run([str(exe), *args], capture_output=True, text=True, env=child_env(),
                          timeout=timeout)


@pytest.mark.parametrize('args, what', [
    (['--kinds', 'drop,meteor'], "error: --kinds: unknown fault kind 'meteor'"),
    (['--minutes', '-2'], 'error: --minutes: must be > 0'),
    (['--seconds', '-1'], 'error: --seconds: must be > 0'),
    (['--rate', '1e6'], 'error: --rate:'),
    (['--rate', '-1'], 'error: --rate: must be >= 0'),
    (['--seconds', '10'], 'error: --minutes/--seconds: 10 s leave no room'),
    (['--period', '0'], 'error: --period:'),
    (['--node-param', 'speed_controller'], 'error: --node-param:'),
])
def test_bad_input_is_one_line_and_exit_2(args, what, tmp_path):
    r = soak(*args, '--out', str(tmp_path / 'o'), timeout=60)
    assert r.returncode == 2, r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(what), r.stderr
    assert not (tmp_path / 'o').exists()


def test_schedule_has_every_kind_is_seeded_and_clears_in_time():
    s = Settings(duration=60.0, seed=7)
    a = make_plan(s, peak_torque=12.8, longest_watchdog=0.08)
    b = make_plan(s, peak_torque=12.8, longest_watchdog=0.08)
    assert [f.as_dict() for f in a.faults] == [f.as_dict() for f in b.faults]
    assert {f.kind for f in a.faults} == set(KINDS)
    for f in a.faults:
        limit = s.restart_recovery if f.kind in ('kill_controller', 'kill_bridge',
                                                 'bus_restart') else s.recovery
        assert 0 < f.start < f.end <= s.duration - limit + 1e-9, f
        if f.kind == 'stop_controller':
            assert f.end - f.start >= 2 * 0.08     # longer than the watchdog
    c = make_plan(Settings(duration=60.0, seed=8), peak_torque=12.8, longest_watchdog=0.08)
    assert [f.kind for f in c.faults] != [f.kind for f in a.faults]


def _trace(n=5000, Ts=0.002, omega=62.83):
    """A clean run: ENABLED, on the setpoint, small current."""
    tr = np.zeros((n, len(COLS)))
    tr[:, COLS['k']] = np.arange(n)
    tr[:, COLS['t']] = tr[:, COLS['run_t']] = np.arange(n) * Ts
    tr[:, COLS['omega']] = omega
    tr[:, COLS['i_q']] = 1.0
    tr[:, COLS['state']] = 1
    return tr


def _events(**kw):
    ev = Events(setpoints=[(0.0, 62.83)])
    for k, v in kw.items():
        setattr(ev, k, v)
    return ev


def _invariants(res):
    return [v['invariant'] for v in res['violations']]


def test_checker_passes_a_clean_trace():
    ev = _events(faults=[{'kind': 'drop', 'start': 2.0, 'end': 3.0}])
    res = check(_trace(), ev, SPEC)
    assert res['violations'] == [] and res['checks']['current'] == 5000
    assert res['recoveries'][0]['recovery_s'] == 0.0


def test_checker_sees_a_current_above_trip():
    tr = _trace()
    tr[1000:1003, COLS['i_q']] = 15.5
    res = check(tr, _events(), SPEC)
    assert _invariants(res) == ['current'] and res['violations'][0]['peak_A'] == 15.5


def test_checker_sees_a_drive_left_enabled_after_a_lost_controller():
    tr = _trace()
    loss = Loss('kill_controller', 'controller', 2.0, 4.0)
    tr[int(2.03 / 0.002):int(4.5 / 0.002), COLS['state']] = 0       # disabled after 30 ms
    assert check(tr, _events(losses=[loss]), SPEC)['violations'] == []
    tr = _trace()
    tr[int(2.09 / 0.002):int(4.5 / 0.002), COLS['state']] = 0       # 90 ms > 40 + 2 + 25 ms
    res = check(tr, _events(losses=[loss]), SPEC)
    assert _invariants(res) == ['disable_after_loss'], res['violations']
    bridge = Loss('kill_bridge', 'bridge', 2.0, 4.0)                 # the inverter's 80 (+27) ms
    assert check(tr, _events(losses=[bridge]), SPEC)['violations'] == []


def test_checker_bounds_a_lost_controller_by_the_inverter_while_commands_are_dropped():
    """The bridge's disable frame is a command frame: while a drop of command frames
    is live it may be lost, and only the inverter's watchdog bounds the loss."""
    tr = _trace()
    loss = Loss('stop_controller', 'controller', 2.0, 4.0)
    tr[int(2.09 / 0.002):int(4.5 / 0.002), COLS['state']] = 0       # disabled at 90 ms
    drop = {'kind': 'drop', 'start': 1.0, 'end': 2.5, 'params': {'p': 0.5, 'targets': 'command'}}
    assert check(tr, _events(losses=[loss], faults=[drop]), SPEC)['violations'] == []
    fb = dict(drop, params={'p': 0.5, 'targets': 'feedback'})      # commands get through
    res = check(tr, _events(losses=[loss], faults=[fb]), SPEC)
    assert 'disable_after_loss' in _invariants(res)
    tr = _trace()                                                   # 80 + 2 + 25 + 20 ms
    tr[int(2.125 / 0.002):int(4.5 / 0.002), COLS['state']] = 0
    delay = {'kind': 'delay', 'start': 1.0, 'end': 2.5,
             'params': {'seconds': 0.02, 'targets': 'both'}}
    assert check(tr, _events(losses=[loss], faults=[delay]), SPEC)['violations'] == []
    tr[int(2.125 / 0.002):int(2.135 / 0.002), COLS['state']] = 1
    res = check(tr, _events(losses=[loss], faults=[delay]), SPEC)
    assert 'disable_after_loss' in _invariants(res)


def test_checker_sees_a_command_applied_after_a_fault_or_disable():
    tr = _trace()
    tr[1000:1500, COLS['state']] = 2          # FAULT at 2 s ...
    tr[1000:1500, COLS['omega']] = 62.83
    res = check(tr, _events(), SPEC)          # ... ENABLED at 3 s with no ~/clear_faults
    assert _invariants(res) == ['no_command_after_disable']
    assert check(tr, _events(clears=[2.9]), SPEC)['violations'] == []
    tr = _trace()
    tr[:10, COLS['state']] = 2                # FAULT from before the first row (bring-up)
    t0 = tr[0, COLS['run_t']]
    assert check(tr, _events(clears=[t0 - 0.001]), SPEC)['violations'] == []
    assert _invariants(check(tr, _events(), SPEC)) == ['no_command_after_disable']
    tr = _trace()
    tr[2000:2200, COLS['state']] = 0          # ~/disable at 4 s acts, but ENABLED at 4.4 s
    res = check(tr, _events(disables=[(3.999, 5.0)]), SPEC)
    assert _invariants(res) == ['no_command_after_disable']
    tr[2000:2500, COLS['state']] = 0
    assert check(tr, _events(disables=[(3.999, 5.0)]), SPEC)['violations'] == []


def test_checker_sees_a_speed_that_does_not_come_back():
    tr = _trace()
    tr[1500:, COLS['omega']] = 40.0           # 22 rad/s off from 3 s on
    res = check(tr, _events(faults=[{'kind': 'drop', 'start': 2.0, 'end': 3.0}]),
                dataclass_replace(SPEC, recovery=2.0))
    assert _invariants(res) == ['recovery']


def test_checker_restarts_the_clock_for_a_fault_during_a_recovery():
    """A drop clears at 2 s and the speed is still out of band when a kill of the
    bridge (a restart kind) starts at 3 s, inside the drop's 2 s: both are measured
    from the kill's end, with the restart's limit. A kill that starts only after the
    drop's deadline has run out excuses nothing."""
    spec = dataclass_replace(SPEC, recovery=2.0, restart_recovery=5.0)
    drop = {'kind': 'drop', 'start': 1.0, 'end': 2.0}
    tr = _trace(n=6000)
    tr[1000:3500, COLS['omega']] = 40.0       # out of band from 2 s to 7 s
    kill = {'kind': 'kill_bridge', 'start': 3.0, 'end': 3.5, 'restarts': True}
    res = check(tr, _events(faults=[drop, kill]), spec)
    assert res['violations'] == [], res['violations']
    assert res['recoveries'][0]['deadline_s'] == pytest.approx(1.5 + 5.0)
    late = {'kind': 'kill_bridge', 'start': 4.5, 'end': 5.0, 'restarts': True}
    res = check(tr, _events(faults=[drop, late]), spec)
    assert [(v['invariant'], v['fault']) for v in res['violations']] == [('recovery', 'drop')]


def dataclass_replace(obj, **kw):
    import dataclasses
    return dataclasses.replace(obj, **kw)


def _report(out):
    return json.loads((out / 'report.json').read_text())


#: the share of motor_sim's periods its real-time clock may miss for the run to count
#: as real time: beyond it the machine, not the drive, decides the timing invariants
REAL_TIME_MISSED = 0.02


def test_soak_60_s_every_fault_kind_no_violation(tmp_path):
    out = tmp_path / 'soak'
    r = soak('--seconds', '60', '--seed', '7', '--out', str(out), timeout=900)
    doc = _report(out)
    assert doc['kinds_not_injected'] == [], doc['kinds_not_injected']
    assert all(doc['faults_by_kind'][k] >= 1 for k in KINDS), doc['faults_by_kind']
    # the invariants that hold by logic whatever the machine's timing (docs/soak.md)
    logic = [v for v in doc['violations'] if v['invariant'] in LOGIC]
    assert logic == [], (r.stdout[-3000:], logic)
    # every invariant, where the simulated inverter kept real time (its clock is
    # hardware on a drive; on a machine too loaded to run it, the timing invariants
    # measure the machine and are reported, not asserted)
    stats = json.loads((out / 'motor_sim_stats.json').read_text())
    missed = stats['missed'] / max(stats['periods'], 1)
    if missed <= REAL_TIME_MISSED:
        assert doc['violations'] == [], (r.stdout[-3000:], doc['violations'])
    else:
        warnings.warn(f'soak: motor_sim missed {missed:.1%} of its periods (more than '
                      f'{REAL_TIME_MISSED:.0%}): timing invariants not asserted; '
                      f'{len(doc["violations"])} violations reported')
    assert r.returncode == (1 if doc['violations'] else 0), r.stdout[-2000:] + r.stderr[-2000:]
    assert doc['checks']['current'] > 20_000 and doc['checks']['disable_after_loss'] > 0
    assert doc['checks']['logs'] >= 2 and (out / 'timeline.png').exists()


def test_soak_with_the_watchdogs_off_is_caught(tmp_path):
    """The bridge's and the inverter's watchdogs switched off: a killed controller
    leaves the drive running on its last command, and the checker says so. (The
    controller's max_command_lag is off too: on a loaded machine its last command
    could be a hold, which disables the drive the watchdogs no longer do.)"""
    out = tmp_path / 'soak'
    r = soak('--seconds', '20', '--kinds', 'kill_controller', '--rate', '0',
             '--restart-recovery', '8', '--node-param', 'drive_bridge:command_timeout=30.0',
             '--node-param', 'motor_sim:watchdog_timeout=10.0',
             '--node-param', 'speed_controller:max_command_lag=0', '--out', str(out),
             timeout=600)
    doc = _report(out)
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    kinds = {v['invariant'] for v in doc['violations']}
    assert 'disable_after_loss' in kinds, doc['violations']

"""Acceptance of the main job: the real loop through ROS and CAN against the offline simulator.

closed_loop (installed executable) starts speed_controller, drive_bridge and motor_sim
(composed in one drive_stack process on python-can's virtual bus, the default, or as
separate processes over a python-can-remote server) and mcap_recorder, and runs
config/scenarios/closed_loop.yaml's load_step_600 in lockstep: 600 r/min from rest,
3 N m applied at 0.6 s and removed at 1.1 s, Ts = 1 ms, the same plant, gains and
shaper as the offline simulator (experiments/simulate.py).

Stated tolerance (docs/closed_loop.md): with the time origins aligned (the pre-roll
sample and the lockstep hold before each breakpoint, experiments/loop_compare.py)
the only difference left is the CAN quantisation (omega 1e-4 rad/s, currents 1 mA,
voltages 10 mV). The shipped 1 ms gains switch on it (the reaching laws' sgn terms
and the FTDO's chatter turn a 1e-4 rad/s difference into a different, equally small
chatter), which moves the speed by about 0.01 rad/s RMS (0.04 max; 0.001 with the
paper's gains, which chatter less at 1 ms). The test allows speed RMS <= 0.03 rad/s
(0.3 r/min) and max <= 0.1 rad/s over all 1600 samples, times within 2 ms and speed
metrics within 0.2 r/min. Misalignment is far outside: a run with the law starting
one sample late and restarting at both load steps differed by 0.26 rad/s RMS and by
8 r/min on the load drop.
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
from pmsm_control.experiments.metrics import METRIC_KEYS
from pmsm_control.experiments.simulate import TRACE_COLUMNS


def run_closed_loop(env, *args, timeout=600):
    return subprocess.run([str(executable('closed_loop')), *args], env=env, capture_output=True,
                          text=True, timeout=timeout)


def children_of(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc, by id)."""
    out = []
    for d in Path('/proc').iterdir():
        if d.name.isdigit():
            try:
                stat = (d / 'stat').read_text()
            except OSError:
                continue
            if int(stat.rsplit(')', 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f'/proc/{pid}/stat')
    return stat.exists() and stat.read_text().rsplit(')', 1)[1].split()[0] != 'Z'


PROCESSES = {'inproc': {'drive_stack', 'mcap_recorder'},
             'remote': {'speed_controller', 'drive_bridge', 'motor_sim', 'can_server',
                        'mcap_recorder'}}


@pytest.mark.parametrize('transport,scenario', [
    ('inproc', 'load_step_600'), ('remote', 'load_step_600'),
    # one period of computation delay: motor_sim apply_at next_period, the controller's
    # predictor on, against the offline simulator with the same delay and predictor
    ('inproc', 'load_step_600_delayed')])
def test_lockstep_loop_reproduces_the_offline_simulator(ros_env, tmp_path, transport, scenario):
    out = tmp_path / 'run'
    r = run_closed_loop(ros_env, '--scenario', scenario, '--mode', 'lockstep',
                        '--transport', transport,
                        '--out', str(out), '--stall-timeout', '120')   # a loaded CI machine
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((out / 'report.json').read_text())
    assert str(out / 'report.md') in r.stdout           # it says where the files went
    assert doc['samples'] == 1600 and doc['notes'] == []
    # the run works, and the report says so beside the metrics (metrics.run_status)
    assert doc['status']['closed_loop']['status'] == 'ok' == doc['status']['offline']['status']
    assert '| status | ok: ' in (out / 'report.md').read_text()
    c = doc['comparison']
    assert c['samples'] == 1600
    assert c['speed_rms'] <= 0.03 and c['speed_max_abs'] <= 0.1, c
    m_loop, m_off = doc['metrics']['closed_loop'], doc['metrics']['offline']
    assert m_off['load_up_drop_rpm'] < -10.0           # the load step is really in there
    for key in METRIC_KEYS:
        a, b = m_loop[key], m_off[key]
        assert (a is None) == (b is None), key
        if a is not None:
            assert abs(a - b) <= (0.002 + 1e-9 if key.endswith('_s') else 0.2), (key, a, b)
    # the trace has the offline simulator's columns, and the load acts where planned
    trace = np.genfromtxt(out / 'trace.csv', delimiter=',', names=True)
    assert tuple(trace.dtype.names) == TRACE_COLUMNS
    assert trace['load_torque'][600] == 3.0 and trace['load_torque'][599] == 0.0
    assert np.all(np.isfinite(trace['d1_hat']))
    # drive disabled at the end, every process ended, and the MCAP log finished
    assert doc['drive_disabled_at_end'] is True
    assert doc['motor_sim']['unanswered'] == 0
    assert doc['transport'] == transport
    assert doc['computation_delay'] == (1 if scenario.endswith('_delayed') else 0)
    assert set(doc['exit_codes']) == PROCESSES[transport]
    assert all(code == 0 for code in doc['exit_codes'].values()), \
        (json.dumps(doc['exit_codes']), r.stderr[-3000:])
    bags = list((out / 'log').glob('*.mcap'))
    assert bags and (out / 'log' / 'metadata.yaml').exists()
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([out / 'log'], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
    # every loop topic is in the log, each sample once (the publishers' history lets
    # the recorder lag, ros_msgs.py); the 60 s count at 1 kHz is bench_mcap.py's
    assert counts.get('/speed_ref', 0) >= 2
    n, resent = doc['motor_sim']['periods'], doc['motor_sim']['resends']
    for topic in ('/drive/state', '/drive/command', '/speed', '/d1_hat', '/joint_states'):
        # a sample motor_sim sent again (no answer within its resend timeout: a loaded
        # machine) is published again with the same seq, and may be answered again
        assert n - 5 <= counts.get(topic, 0) <= n + resent + 5, (topic, counts.get(topic), n)
    assert counts.get('/motor_sim/true_state', 0) > 0
    # The log is on the simulated time: motor_sim publishes /clock at t = k Ts; the
    # recorder (use_sim_time) records it, every tick k Ts once and in order (read back
    # by the independent mcap reader), and stamps each message with the /clock published
    # last before it, so every log time lies in the run's simulated time, not near the
    # wall clock's epoch. `analyze` takes the drive's samples by seq, with Ts read
    # from /clock: it needs no --sample-period.
    from mcap.reader import make_reader
    ticks, log_times = [], []
    for f in sorted(bags):
        with open(f, 'rb') as fh:
            for _sch, ch, m in make_reader(fh).iter_messages():
                log_times.append(m.log_time)
                if ch.topic == '/clock':
                    ticks.append(int.from_bytes(m.data[4:8], 'little', signed=True)
                                 * 10**9 + int.from_bytes(m.data[8:12], 'little'))
    ts_ns = 1_000_000
    assert ticks and ticks[0] <= 5 * ts_ns, ticks[:3]
    assert ticks == list(range(ticks[0], (n + 1) * ts_ns, ts_ns)), ticks[-3:]
    assert 0 <= min(log_times) and max(log_times) <= (n + 1) * ts_ns, max(log_times)
    # stamped by the publication order (logs/sim_time.py): sample k at k Ts
    from pmsm_control.logs.series import read_log
    st = read_log(out / 'log').series['/drive/state']
    dev = st.t_ns - st.values[:, 0] * ts_ns
    assert np.percentile(np.abs(dev), 99) <= ts_ns and np.max(np.abs(dev)) <= 5 * ts_ns, dev
    r = subprocess.run([str(executable('analyze')), str(out / 'log'),
                        '--json', str(tmp_path / 'analyze.json')], env=ros_env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    logged = json.loads((tmp_path / 'analyze.json').read_text())['logs'][0]
    assert logged['status'] == 'ok', logged['reason']
    assert logged['time_base'] == {'kind': 'sample_clock', 'sample_period': 0.001,
                                   'from': '/clock'}
    m_log = logged['metrics']
    for key in METRIC_KEYS:
        a, b = m_log[key], m_off[key]
        assert (a is None) == (b is None), key
        if a is not None:   # the log holds the CAN-quantised, measured speed
            assert abs(a - b) <= (0.002 + 1e-9 if key.endswith('_s') else 0.2), (key, a, b)


def test_lockstep_loop_behind_the_servo_drive_reproduces_the_offline_simulator(ros_env, tmp_path):
    """motor_sim with the servo_2500 drive (--drive): the loop runs on what the drive
    measures, the offline run uses the same drive and seed from motor_sim's sample k0.

    Stated tolerance (docs/closed_loop.md): the drive is discontinuous (the dead time's
    sign at each current zero crossing, the ADC's and the encoder's steps), so the CAN
    quantisation (1 mA, 1e-4 rad/s, 10 mV) that the ideal drive turns into 0.01 rad/s
    flips one of its steps sooner or later, and from there the two runs are two
    realisations of the same noise. PI (no sgn term) shows the alignment: the first 30
    samples agree within 0.05 rad/s and 0.08 A (measured: 0.012 rad/s, 0.016 A; a
    drive started one sample early or late, or with another seed, is off by 0.1-0.27
    rad/s and 0.2-0.3 A). Over the run the load dips agree within 15 r/min (of 160;
    measured: 7) and the steady ripple within 40 % (measured: 15-20 %); analyze computes
    it from the MCAP log too."""
    out = tmp_path / 'run'
    r = run_closed_loop(ros_env, '--scenario', 'load_step_600', '--mode', 'lockstep',
                        '--controller', 'pi', '--drive', 'servo_2500',
                        '--out', str(out), '--stall-timeout', '120')
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((out / 'report.json').read_text())
    assert doc['samples'] == 1600 and doc['notes'] == [], doc['notes']
    assert doc['drive']['name'] == 'servo_2500' and doc['drive']['seed'] == 1
    assert doc['motor_sim']['drive'] == 'servo_2500' and doc['motor_sim']['unanswered'] == 0
    loop = np.genfromtxt(out / 'trace.csv', delimiter=',', names=True)
    off = np.genfromtxt(out / 'offline_trace.csv', delimiter=',', names=True)
    assert np.max(np.abs(loop['speed'][:30] - off['speed'][:30])) <= 0.05
    for c in ('i_d', 'i_q'):
        assert np.max(np.abs(loop[c][:30] - off[c][:30])) <= 0.08, c
    m_loop, m_off = doc['metrics']['closed_loop'], doc['metrics']['offline']
    assert m_off['load_up_drop_rpm'] < -100.0
    for key in ('load_up_drop_rpm', 'load_down_rise_rpm'):
        assert abs(m_loop[key] - m_off[key]) <= 15.0, (key, m_loop[key], m_off[key])

    def close(a, b, what, tol):
        for key in ('speed_ripple_p2p_rpm', 'speed_ripple_rms_rpm', 'iq_ripple_rms_a',
                    'uq_chatter_v_per_s', 'current_rms_a'):
            assert b[key] > 0 and abs(a[key] - b[key]) <= tol * b[key], (what, key, a, b)
    close(doc['ripple']['closed_loop'], doc['ripple']['offline'], 'trace', 0.4)
    # a real drive's ripple is there (the ideal drive settles to 0.0 r/min)
    assert doc['ripple']['offline']['speed_ripple_p2p_rpm'] > 2.0
    # from the log: the measured speed and currents, as the offline law measured them
    # From the log (a status band for a noisy log: the PI ripple is 25 r/min p2p): the
    # drive's measured samples by seq. Not compared with the offline figures: the log's
    # setpoints are placed by the recorder's log time, which lags behind a lockstep loop
    # by a varying amount on a loaded machine, and a load step placed 0.1 s late puts
    # its transient into the steady window (docs/closed_loop.md).
    r = subprocess.run([str(executable('analyze')), str(out / 'log'), '--sample-period',
                        '0.001', '--status-band', '30', '--json', str(tmp_path / 'analyze.json')],
                       env=ros_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    logged = json.loads((tmp_path / 'analyze.json').read_text())['logs'][0]
    assert all(isinstance(v, float) and v > 0 for v in logged['ripple'].values()), logged


RPM = 60.0 / (2.0 * np.pi)
#: every plant factor motor_sim takes but Phi (flux_plus30_600 has Phi; L is L_d and L_q
#: together): L_d != L_q makes the plant salient, so the reluctance torque acts too
ALL_SCALES = {'R_s': 1.5, 'L_d': 0.7, 'L_q': 1.3, 'J': 1.5, 'B': 3.0}
SCALES_YAML = f"""defaults: {{control_period: 1.0e-3, duration: 1.0}}
scenarios:
  - name: plant_scales_600
    description: 600 r/min, 1 N m step at 0.5 s, the true plant scaled
    speed_ref: [[0.0, 62.831853]]
    load_torque: [[0.0, 0.5], [0.5, 1.5]]
    plant: {ALL_SCALES}
"""


def offline(scenario_file, name, **replace):
    """The offline simulator's trace of scenario ``name`` with fields replaced (the
    shipped gains and motor, closed_loop's defaults)."""
    import dataclasses

    from pmsm_control.config_files import package_config
    from pmsm_control.control.registry import load_gains_file, make_controller
    from pmsm_control.experiments.scenario import load_scenarios, select
    from pmsm_control.experiments.simulate import simulate
    from pmsm_control.model.params import load_motor_file

    sc = dataclasses.replace(select(load_scenarios(scenario_file), [name])[0], **replace)
    gains = load_gains_file(package_config('controllers.yaml'))
    motor, limits = load_motor_file(package_config('motor.yaml'))
    ctrl = make_controller('bntsmc_ftdo', gains, motor, limits, sc.control_period)
    trace = simulate(sc, ctrl, motor, limits, gains['shaper'].tau).trace
    return {c: trace[:, i] for i, c in enumerate(TRACE_COLUMNS)}


@pytest.mark.parametrize('scenario', ['reverse_600', 'flux_plus30_600', 'gain_change_600',
                                      'plant_scales_600'])
def test_lockstep_scenarios_match_the_offline_simulator(ros_env, tmp_path, scenario):
    """The other scenarios of closed_loop.yaml, and every plant factor of motor_sim,
    through the real nodes (inproc, lockstep, not recorded: the log is
    test_lockstep_loop_reproduces_the_offline_simulator's), against the offline
    simulator with the same scenario. Trajectory tolerances are that test's (speed RMS
    <= 0.03 rad/s, max <= 0.1 rad/s); the speed metrics are held to 1 r/min, not 0.2:
    they are extremes of the speed (a dip, a band), which differ by no more than the
    trajectory's max difference (0.1 rad/s = 0.95 r/min), and these scenarios' load
    steps are where the CAN quantisation moves the chatter most (measured, the same
    in every lockstep run: up to 0.087 rad/s at the 2 N m step of gain_change_600,
    load drops 0.26-0.48 r/min apart).

    - reverse_600: through zero speed to -600 r/min under load.
    - flux_plus30_600 and plant_scales_600 (a scenario file written here: R_s, L_d,
      L_q, J, B scaled, L_d != L_q): motor_sim applies the plant factors. The loop
      agrees with the offline run of the same factors, and is far from the offline
      run of the nominal plant (so factors motor_sim ignored would fail).
    - gain_change_600: closed_loop sets bntsmc.c1 and ftdo.L1 on the running
      speed_controller at 0.7 s under 2 N m (its parameter services, as `ros2 param
      set`); the offline run applies the same change through the same bumpless
      hand-over (experiments/live_changes.py). The jump in u_q at the change and the
      dip of the 3 N m step after it agree with the offline run, and the dip differs
      from the unchanged run's by several r/min (so an ignored change would fail).
    """
    from pmsm_control.config_files import package_config

    out = tmp_path / 'run'
    if scenario == 'plant_scales_600':
        scen_file = tmp_path / 'scales.yaml'
        scen_file.write_text(SCALES_YAML)
    else:
        scen_file = package_config('scenarios/closed_loop.yaml')
    r = run_closed_loop(ros_env, '--scenarios', str(scen_file), '--scenario', scenario,
                        '--mode', 'lockstep', '--no-record', '--out', str(out),
                        '--stall-timeout', '120')
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((out / 'report.json').read_text())
    n = int(round({'reverse_600': 1.4, 'gain_change_600': 1.4,
                   'plant_scales_600': 1.0}.get(scenario, 1.6) / 1e-3))
    assert doc['samples'] == n and doc['notes'] == [], doc['notes']
    assert doc['status']['closed_loop']['status'] == 'ok' == doc['status']['offline']['status']
    c = doc['comparison']
    assert c['samples'] == n and c['speed_rms'] <= 0.03 and c['speed_max_abs'] <= 0.1, c
    m_loop, m_off = doc['metrics']['closed_loop'], doc['metrics']['offline']
    for key in METRIC_KEYS:
        a, b = m_loop[key], m_off[key]
        assert (a is None) == (b is None), key
        if a is not None:
            assert abs(a - b) <= (0.002 + 1e-9 if key.endswith('_s') else 1.0), (key, a, b)
    assert doc['drive_disabled_at_end'] is True and doc['motor_sim']['unanswered'] == 0
    assert all(code == 0 for code in doc['exit_codes'].values()), doc['exit_codes']
    trace = np.genfromtxt(out / 'trace.csv', delimiter=',', names=True)
    off = np.genfromtxt(out / 'offline_trace.csv', delimiter=',', names=True)
    w, w_off = trace['speed'], off['speed']
    if scenario == 'reverse_600':
        k_rev = 600
        assert w[k_rev - 1] > 60.0 and abs(w[-1] + 62.831853) < 0.5, (w[k_rev - 1], w[-1])
        assert np.any(w[k_rev:] < 0.0) and np.all(trace['speed_ref'][k_rev:] < 0.0)
    if scenario in ('flux_plus30_600', 'plant_scales_600'):
        nominal = offline(scen_file, scenario, plant={})['speed']
        far = np.max(np.abs(w - nominal))
        assert far > 10 * c['speed_max_abs'] and far > 0.5, (far, c['speed_max_abs'])
    if scenario == 'gain_change_600':
        k, k_load = 700, 1000
        assert doc['parameter_changes'] == [
            {'sample': k, 'parameters': {'bntsmc.c1': 40.0, 'ftdo.L1': 160.0}}]
        # The jump in u_q across the change, of the 10-sample means (the law's sgn terms
        # chatter by about +/-0.67 V sample to sample, in the loop possibly in
        # anti-phase with the offline run: docs/closed_loop.md), against the offline
        # one; and no step at the change beyond the chatter before it (bumpless).
        def jump(u):
            return u[k:k + 10].mean() - u[k - 10:k].mean()
        assert abs(jump(trace['u_q']) - jump(off['u_q'])) <= 0.1, \
            (jump(trace['u_q']), jump(off['u_q']))
        chatter = np.max(np.abs(np.diff(trace['u_q'][k - 100:k])))
        assert abs(trace['u_q'][k] - trace['u_q'][k - 1]) <= chatter + 0.05, chatter
        dip = (w[k_load:].min() - 62.831853) * RPM
        dip_off = (w_off[k_load:].min() - 62.831853) * RPM
        unchanged = offline(scen_file, scenario, parameters=())['speed']
        dip_unchanged = (unchanged[k_load:].min() - 62.831853) * RPM
        assert abs(dip - dip_off) <= 1.0, (dip, dip_off)
        assert dip_off < dip_unchanged - 5.0, (dip_off, dip_unchanged)
        # after the change and before the load step the loop follows the changed law
        assert np.max(np.abs(w[k:k_load] - w_off[k:k_load])) <= 0.1


@pytest.mark.parametrize('transport,victim_name', [('inproc', 'drive_stack'),
                                                 ('remote', 'motor_sim')])
def test_a_node_that_dies_ends_the_run_with_one_line_and_no_leftovers(ros_env, tmp_path,
                                                                      transport, victim_name):
    out = tmp_path / 'run'
    proc = subprocess.Popen([str(executable('closed_loop')), '--out', str(out),
                             '--scenario', 'step_600', '--no-record', '--transport', transport],
                            env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        victim, seen = None, set()
        deadline = time.monotonic() + 120
        while victim is None and time.monotonic() < deadline and proc.poll() is None:
            for pid in children_of(proc.pid):
                seen.add(pid)
                try:
                    cmd = Path(f'/proc/{pid}/cmdline').read_bytes()
                except OSError:
                    continue
                # the installed executable named victim_name (after its interpreter)
                exe = b'/lib/pmsm_control/' + victim_name.encode()
                if any(c.endswith(exe) for c in cmd.split(b'\0')[:3]):
                    victim = pid
            time.sleep(0.05)
        assert victim is not None, f'{victim_name} never started'
        time.sleep(1.0)
        os.kill(victim, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 2
    lines = [ln for ln in err.splitlines() if ln.startswith('error:')]
    assert len(lines) == 1 and victim_name in lines[0], err[-2000:]
    seen.update(children_of(proc.pid))
    assert not [p for p in seen if alive(p)], 'processes left behind'


def test_startup_timeout_is_one_line_exit_2(ros_env, tmp_path):
    r = run_closed_loop(ros_env, '--out', str(tmp_path / 'run'), '--startup-timeout', '0.5',
                        '--no-record')
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith('error:')]
    assert len(lines) == 1 and 'did not come up within 0.5 s' in lines[0], r.stderr[-2000:]


BAD = [
    (['--scenario', 'nope'], "unknown scenario 'nope'"),
    (['--scenarios', '/nonexistent.yaml'], '/nonexistent.yaml: no such file'),
    (['--controller', 'lqr'], 'controller'),
    (['--mode', 'fast'], '--mode'),
    (['--transport', 'udp_multicast'], '--transport'),
    (['--stall-timeout', '0'], '--stall-timeout'),
    (['--cpu', 'fast'], '--cpu'),
    (['--realtime-priority', '100'], '--realtime-priority'),
]


def test_bad_arguments_are_one_line_exit_2(ros_env, tmp_path):
    """Every bad-input path, in parallel: one line, exit 2, nothing started or written."""
    procs = [(subprocess.Popen([str(executable('closed_loop')), '--out', str(tmp_path / f'r{i}'),
                                *args], env=ros_env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True), text, tmp_path / f'r{i}')
             for i, (args, text) in enumerate(BAD)]
    for proc, text, out in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (text, err)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith('error:') and text in lines[0], err
        assert not out.exists()


def test_realtime_mode_runs_as_a_synchronous_drive_and_reports(ros_env, tmp_path):
    """Real time through the default wiring: what it must do on any machine (the
    timing figures are bench_closed_loop.py's, not a test's): run the scenario on
    the wall clock, with one period of delay and the predictor, stop everything
    and say in the report what happened."""
    out = tmp_path / 'run'
    r = run_closed_loop(ros_env, '--scenario', 'step_600', '--mode', 'realtime',
                        '--out', str(out), '--stall-timeout', '120')
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((out / 'report.json').read_text())
    # d1_hat from the controller's batches, one per answered sample
    # (matched by seq; the first samples, before the drive is enabled, carry NaN)
    assert not any('d1_hat left empty' in n for n in doc['notes']), doc['notes']
    trace = np.genfromtxt(out / 'trace.csv', delimiter=',', names=True)
    d1 = trace['d1_hat'][len(trace) // 10:]
    assert np.isfinite(d1).mean() > 0.99 and np.ptp(d1[np.isfinite(d1)]) > 0
    # the log holds no topic of one message per sample; analyze reads the batches
    from mcap_helpers import rosbags_counts
    from pmsm_control.logs.analyze import analyze_log
    counts = rosbags_counts(out / 'log')
    assert '/speed' not in counts and '/drive/state' not in counts, counts
    assert 0 < counts['/speed_controller/observed'] <= doc['samples'] / 40, counts
    res = analyze_log(str(out / 'log'))
    assert res['from_observed'] == ['/speed', '/iq', '/id', '/d1_hat', '/drive/state',
                                    '/drive/command']
    assert res['status'].ok, res['status'].reason
    # the log's speed is what motor_sim measured: the same samples as the trace's speed
    assert abs(res['metrics']['response_time_s'] - doc['metrics']['closed_loop']['response_time_s']) < 0.01
    assert (doc['mode'], doc['transport'], doc['computation_delay']) == ('realtime', 'inproc', 1)
    assert doc['exit_codes'] == {'drive_stack': 0, 'mcap_recorder': 0}, doc['exit_codes']
    stats = doc['motor_sim']
    assert stats['mode'] == 'realtime' and stats['periods'] >= 1000
    assert stats['realtime_priority'] == 51          # the inverter clock above the reader (50)
    assert stats['priority_error'] is None or 'not permitted' in stats['priority_error']
    params = (out / 'params' / 'drive_stack.yaml').read_text()
    assert 'realtime_priority: 50' in params     # the bridge's CAN reader
    log = (out / 'logs' / 'drive_stack.log').read_text()
    assert 'Traceback' not in log
    assert 'apply_at: next_period' in params and 'delay_compensation: true' in params
    # a machine that cannot keep up says so in the report instead of failing silently
    if not doc['drive_disabled_at_end']:
        assert any('tripped' in n or 'drive state at the end' in n for n in doc['notes'])
    if stats['missed']:
        assert any('missed' in n for n in doc['notes'])


@pytest.mark.parametrize('change, text', [
    ('{bntsmc.nope: 1.0}', 'parameters[0].bntsmc.nope: unknown speed_controller parameter'),
    ('{control_period: 2.0e-3}', 'parameters[0].control_period: read-only'),
    ('{bntsmc.p1: 11}', 'parameters[0].bntsmc.p1'),              # 11/5 outside (1, 2)
])
def test_bad_live_change_is_one_line_exit_2_before_anything_starts(ros_env, tmp_path, change,
                                                                   text):
    scen = tmp_path / 'bad.yaml'
    scen.write_text('defaults: {control_period: 1.0e-3, duration: 0.5}\nscenarios:\n'
                    '  - {name: bad, speed_ref: 10.0, load_torque: 0.0, '
                    f'parameters: [[0.2, {change}]]}}\n')
    out = tmp_path / 'run'
    r = run_closed_loop(ros_env, '--scenarios', str(scen), '--scenario', 'bad', '--out', str(out),
                        timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith('error: scenarios.bad.') and text in lines[0], lines
    assert not out.exists()

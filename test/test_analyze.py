"""analyze: the metrics module's results from recorded logs, CSV/plots/JSON, bad input."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap_helpers import F64_HASH, chunk_spans, f64

from pmsm_control.experiments.metrics import band_rad_s, compute_metrics
from pmsm_control.logs.analyze import main
from pmsm_control.logs.writer import BagWriter, TopicInfo, qos_entry

T0 = 1_700_000_000_000_000_000
RPM = 60 / (2 * math.pi)
REF = 62.83          # rad/s (600 r/min)
TAU = 0.02           # s, first-order speed response
DROP, RISE = -20.0, 13.0   # r/min, load up / load down deviation peaks


def synthetic(dt=1e-3, duration=1.5):
    """A step at 0.1 s (first order, tau 20 ms), load up at 0.8 s, load down at 1.2 s."""
    t = np.arange(0.0, duration, dt)
    ref = np.where(t >= 0.1, REF, 0.0)
    w = np.where(t >= 0.1, REF * (1 - np.exp(-(t - 0.1) / TAU)), 0.0)
    load = np.where((t >= 0.8) & (t < 1.2), 1.0, 0.0)

    def bump(t0, peak_rpm):   # rises in 10 ms, decays linearly over 50 ms
        x = t - t0
        shape = np.where((x >= 0) & (x < 0.01), x / 0.01,
                         np.where((x >= 0.01) & (x < 0.06), 1 - (x - 0.01) / 0.05, 0.0))
        return shape * peak_rpm / RPM
    return t, ref, w + bump(0.8, DROP) + bump(1.2, RISE), load


def write_on_change(bag, last: dict, ns: int, values: dict) -> None:
    """Each Float64 topic of ``values`` written when its value changed (setpoints)."""
    for name, v in values.items():
        if last.get(name) != v:
            bag.write(name, ns, f64(v))
            last[name] = v


def write_ours(path, t, ref, w, load, iq=None):
    """Like the recorder: /speed every sample, /speed_ref and /load_torque on change."""
    f64_topics = ['/speed', '/speed_ref', '/load_torque', '/iq', '/d1_hat']
    with BagWriter(path) as bag:
        for name in f64_topics:
            bag.add_topic(TopicInfo(name, 'std_msgs/msg/Float64', [qos_entry()], F64_HASH))
        last = {}
        for k, tk in enumerate(t):
            ns = T0 + int(round(tk * 1e9))
            write_on_change(bag, last, ns, {'/speed_ref': ref[k], '/load_torque': load[k]})
            bag.write('/speed', ns, f64(w[k]))
            bag.write('/iq', ns, f64(0.0 if iq is None else iq[k]))
            bag.write('/d1_hat', ns, f64(-1.0))


def write_rosbags(path, t, ref, w, load):
    """The same signals through rosbags' writer (stand-in for `ros2 bag record`)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    Float64 = ts.types['std_msgs/msg/Float64']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as bag:
        conns = {name: bag.add_connection(name, 'std_msgs/msg/Float64', typestore=ts)
                 for name in ('/speed', '/speed_ref', '/load_torque')}
        last = {}
        for k, tk in enumerate(t):
            ns = T0 + int(round(tk * 1e9))
            for name, v in (('/speed_ref', ref[k]), ('/load_torque', load[k]),
                            ('/speed', w[k])):
                if name == '/speed' or last.get(name) != v:
                    bag.write(conns[name], ns, ts.serialize_cdr(Float64(data=float(v)),
                                                                'std_msgs/msg/Float64'))
                    last[name] = v


def run(capsys, *args):
    code = main(list(map(str, args)))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_metrics_from_a_log_equal_the_metrics_module(tmp_path, capsys):
    t, ref, w, load = synthetic()
    write_ours(tmp_path / 'ours', t, ref, w, load)
    code, out, err = run(capsys, tmp_path / 'ours', '--json', tmp_path / 'm.json')
    assert code == 0 and not err
    got = json.loads((tmp_path / 'm.json').read_text())['logs'][0]['metrics']
    assert got == pytest.approx(compute_metrics(t, ref, w, load), abs=1e-9)
    # And the values the signals were built with.
    assert got['overshoot_rpm'] == pytest.approx(0.0, abs=1e-6)
    # First order: in band once REF exp(-x/tau) <= band, x = tau ln(REF / band).
    assert got['response_time_s'] == pytest.approx(TAU * math.log(REF / band_rad_s(REF)),
                                                   abs=1.5e-3)
    assert got['load_up_drop_rpm'] == pytest.approx(DROP, abs=0.2)
    assert got['load_down_rise_rpm'] == pytest.approx(RISE, abs=0.2)
    assert 'overshoot_rpm' in out and 'ours' in out


def test_ripple_metrics_from_a_log(tmp_path, capsys):
    """The ripple of the recorded signals (metrics.ripple_metrics): a speed ripple and
    an i_q ripple written into the log come back."""
    from pmsm_control.experiments.metrics import ripple_metrics
    t, ref, w, load = synthetic()
    w = w + np.where((t > 0.4) & (t < 0.8), 2.0 / RPM * np.sin(2 * np.pi * 40 * t), 0.0)
    iq = 1.0 + 0.1 * np.sin(2 * np.pi * 90 * t)
    write_ours(tmp_path / 'ours', t, ref, w, load, iq=iq)
    code, out, err = run(capsys, tmp_path / 'ours', '--json', tmp_path / 'm.json')
    assert code == 0
    got = json.loads((tmp_path / 'm.json').read_text())['logs'][0]['ripple']
    want = ripple_metrics(t, ref, w, load, None, iq, None)
    assert got['speed_ripple_p2p_rpm'] == pytest.approx(4.0, rel=0.02)
    assert got['iq_ripple_rms_a'] == pytest.approx(0.1 / np.sqrt(2), rel=0.02)
    for key in ('speed_ripple_p2p_rpm', 'speed_ripple_rms_rpm', 'iq_ripple_rms_a'):
        assert got[key] == pytest.approx(want[key], rel=1e-9)
    assert got['uq_chatter_v_per_s'] is None            # no /drive/command in this log
    assert 'speed_ripple_p2p_rpm' in out


def test_rosbags_written_log_gives_the_same_metrics(tmp_path, capsys):
    t, ref, w, load = synthetic()
    write_ours(tmp_path / 'ours', t, ref, w, load)
    write_rosbags(tmp_path / 'rb', t, ref, w, load)
    (mcap,) = (tmp_path / 'rb').glob('*.mcap')
    code, out, _ = run(capsys, tmp_path / 'ours', tmp_path / 'rb', mcap,
                       '--json', tmp_path / 'm.json')
    assert code == 0
    logs = json.loads((tmp_path / 'm.json').read_text())['logs']
    # rosbags names its file like the bag (rb/rb.mcap): names are made unique.
    assert [x['name'] for x in logs] == ['ours', 'rb', 'rb_2']
    assert logs[1]['metrics'] == pytest.approx(logs[0]['metrics'], abs=1e-9)
    assert logs[2]['metrics'] == pytest.approx(logs[0]['metrics'], abs=1e-9)
    header = out.splitlines()[0].split()
    assert header == ['metric', 'ours', 'rb', 'rb_2']   # side by side


def write_observed(path, t, ref, w, load, iq, batch=50):
    """Like closed_loop's real-time recorder: /speed_ref and /load_torque on change and
    speed_controller/observed in batches of ``batch`` rows (the last one partial), each
    batch logged a little after its last sample, out of step with the setpoints."""
    from rclpy.serialization import serialize_message

    from pmsm_control.nodes.observed import OBSERVED_FIELDS, ObservedBatch
    with BagWriter(path) as bag:
        for name in ('/speed_ref', '/load_torque'):
            bag.add_topic(TopicInfo(name, 'std_msgs/msg/Float64', [qos_entry()], F64_HASH))
        bag.add_topic(TopicInfo('/speed_controller/observed', 'std_msgs/msg/Float64MultiArray',
                                [qos_entry()], ''))
        b, last = ObservedBatch(batch), {}
        for k, tk in enumerate(t):
            ns = T0 + int(round(tk * 1e9))
            write_on_change(bag, last, ns, {'/speed_ref': ref[k], '/load_torque': load[k]})
            row = dict(seq=1000 + k, stamp=ns * 1e-9, reference=ref[k], omega=w[k], i_d=0.0,
                       i_q=iq[k], d1_hat=-1.0, u_d=0.5, u_q=2.0 + iq[k])
            msg = b.add(*(row[f] for f in OBSERVED_FIELDS))
            if msg is not None:
                bag.write('/speed_controller/observed', ns + 3_000_000, serialize_message(msg))
        if (msg := b.take()) is not None:
            bag.write('/speed_controller/observed', ns + 3_000_000, serialize_message(msg))


def test_a_log_of_observed_batches_gives_the_per_sample_logs_metrics(tmp_path, capsys):
    """Real time records speed_controller/observed in place of /speed, /iq, /d1_hat,
    /drive/command: the same trace, metrics and ripple as the per-sample log, each
    value at its sample's stamp, not at the batch's log time."""
    t, ref, w, load = synthetic()
    iq = 1.0 + 0.1 * np.sin(2 * np.pi * 90 * t)
    write_ours(tmp_path / 'ours', t, ref, w, load, iq=iq)
    write_observed(tmp_path / 'obs', t, ref, w, load, iq, batch=47)    # 1500 = 31 x 47 + 43
    code, out, err = run(capsys, tmp_path / 'ours', tmp_path / 'obs', '--json',
                         tmp_path / 'm.json', '--csv', tmp_path / 'csv')
    assert code == 0 and not err, err
    ours, obs = json.loads((tmp_path / 'm.json').read_text())['logs']
    # the stamps are float seconds since 1970: 0.24 us apart there, so times agree to 1 us
    assert obs['metrics'] == pytest.approx(ours['metrics'], abs=1e-6)
    for key in ('speed_ripple_p2p_rpm', 'iq_ripple_rms_a'):
        assert obs['ripple'][key] == pytest.approx(ours['ripple'][key], rel=1e-9)
    assert obs['ripple']['uq_chatter_v_per_s'] is not None     # u_q from the rows
    import csv
    with open(tmp_path / 'csv' / 'obs.csv', newline='') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(t)
    assert {float(r['d1_hat']) for r in rows} == {-1.0}
    assert float(rows[-1]['u_q']) == pytest.approx(2.0 + iq[-1])


def test_observed_with_another_layout_is_one_error_line(tmp_path, capsys):
    from rclpy.serialization import serialize_message

    from pmsm_control.nodes.true_state import pack_rows
    with BagWriter(tmp_path / 'bad') as bag:
        bag.add_topic(TopicInfo('/speed_ref', 'std_msgs/msg/Float64', [qos_entry()], F64_HASH))
        bag.add_topic(TopicInfo('/speed_controller/observed', 'std_msgs/msg/Float64MultiArray',
                                [qos_entry()], ''))
        bag.write('/speed_ref', T0, f64(1.0))
        bag.write('/speed_controller/observed', T0 + 1, serialize_message(pack_rows([])))
    _expect_error(capsys, tmp_path / 'bad', match="expected rows of seq,stamp")


def test_csv_and_plots(tmp_path, capsys):
    from pmsm_control.experiments.simulate import TRACE_COLUMNS
    t, ref, w, load = synthetic(duration=1.0)
    iq = np.linspace(0, 1, len(t))
    write_ours(tmp_path / 'a', t, ref, w, load, iq=iq)
    write_ours(tmp_path / 'b', t, ref, w, load)
    code, _, _ = run(capsys, tmp_path / 'a', tmp_path / 'b', '--csv', tmp_path / 'csv',
                     '--plots', tmp_path / 'plots')
    assert code == 0
    lines = (tmp_path / 'csv' / 'a.csv').read_text().splitlines()
    assert lines[0] == ','.join(TRACE_COLUMNS)
    data = np.loadtxt(tmp_path / 'csv' / 'a.csv', delimiter=',', skiprows=1)
    col = {c: i for i, c in enumerate(TRACE_COLUMNS)}
    assert len(data) == len(t)
    assert data[:, col['speed']] == pytest.approx(w, abs=1e-6)
    assert data[:, col['i_q']] == pytest.approx(iq, abs=1e-6)
    assert np.isnan(data[:, col['u_d']]).all()   # no /drive/command in this log
    for name in ('a.png', 'b.png', 'compare_speed.png'):
        assert (tmp_path / 'plots' / name).read_bytes()[:4] == b'\x89PNG'


def test_truncated_log_is_read_with_a_warning(tmp_path, capsys):
    t, ref, w, load = synthetic()
    write_ours(tmp_path / 'run', t, ref, w, load)
    path = tmp_path / 'run' / 'run_0.mcap'
    data = path.read_bytes()
    path.write_bytes(data[:len(data) - 200])   # summary gone, chunks intact
    code, out, err = run(capsys, tmp_path / 'run')
    assert code == 0 and 'overshoot_rpm' in out
    assert err.count('warning:') == 1 and 'summary' in err


def _expect_error(capsys, *args, match):
    with pytest.raises(SystemExit) as exc:
        main(list(map(str, args)))
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.count('\n') == 1 and err.startswith('error: ') and match in err, err


def test_bad_input_is_one_error_line_and_exit_2(tmp_path, capsys):
    _expect_error(capsys, tmp_path / 'missing.mcap', match='no such file')
    (tmp_path / 'notes.mcap').write_text('not an mcap file\n')
    _expect_error(capsys, tmp_path / 'notes.mcap', match='not an MCAP file')
    (tmp_path / 'empty.mcap').write_bytes(b'')
    _expect_error(capsys, tmp_path / 'empty.mcap', match='not an MCAP file')
    (tmp_path / 'emptydir').mkdir()
    _expect_error(capsys, tmp_path / 'emptydir', match='no .mcap file')
    with BagWriter(tmp_path / 'noref') as bag:
        bag.add_topic(TopicInfo('/speed', 'std_msgs/msg/Float64', [], F64_HASH))
        for k in range(10):
            bag.write('/speed', T0 + k * 1_000_000, f64(1.0))
    _expect_error(capsys, tmp_path / 'noref', match='no /speed_ref')
    with BagWriter(tmp_path / 'nospeed') as bag:
        bag.add_topic(TopicInfo('/speed_ref', 'std_msgs/msg/Float64', [], F64_HASH))
        bag.write('/speed_ref', T0, f64(1.0))
    _expect_error(capsys, tmp_path / 'nospeed', match='no speed in the log')
    # Cut inside the first chunk: no complete chunk, so no messages at all.
    t, ref, w, load = synthetic(duration=0.2)
    write_ours(tmp_path / 'cut', t, ref, w, load)
    path = tmp_path / 'cut' / 'cut_0.mcap'
    start, _end = chunk_spans(path)[0]
    path.write_bytes(path.read_bytes()[:start + 100])
    _expect_error(capsys, tmp_path / 'cut', match='no speed in the log')
    # The drive's sample clock needs the drive samples, and a positive period.
    write_ours(tmp_path / 'nostate', *synthetic(duration=0.2))
    _expect_error(capsys, tmp_path / 'nostate', '--sample-period', '0.001',
                  match='needs the drive samples')
    _expect_error(capsys, tmp_path / 'nostate', '--sample-period', '0', match='--sample-period')


def test_installed_executable_exit_code(spawn, tmp_path):
    proc = spawn('analyze', str(tmp_path / 'missing'))
    proc.popen.wait(60)
    assert proc.popen.returncode == 2
    assert 'error: ' in proc.output() and 'missing' in proc.output()


def write_trace(path, tr):
    """A simulator trace as the recorder logs a run: /speed, /iq, /id every sample,
    /speed_ref and /load_torque on change (no /drive/command: no voltages)."""
    from pmsm_control.experiments.simulate import COL
    with BagWriter(path) as bag:
        for name in ('/speed', '/speed_ref', '/load_torque', '/iq', '/id'):
            bag.add_topic(TopicInfo(name, 'std_msgs/msg/Float64', [qos_entry()], F64_HASH))
        last = {}
        for row in tr:
            ns = T0 + int(round(row[COL['t']] * 1e9))
            for name, col in (('/speed_ref', 'speed_ref'), ('/load_torque', 'load_torque')):
                if last.get(name) != row[COL[col]]:
                    bag.write(name, ns, f64(row[COL[col]]))
                    last[name] = row[COL[col]]
            for name, col in (('/speed', 'speed'), ('/iq', 'i_q'), ('/id', 'i_d')):
                bag.write(name, ns, f64(row[COL[col]]))


def _simulated(controller, Ts=1e-3):
    """600 r/min under 0.5 N m at Ts with the paper's gain set (1 ms: its PI cascade
    trips, BNTSMC+FTDO holds)."""
    from plant_loop import PAPER
    from pmsm_control.control.registry import make_controller
    from pmsm_control.experiments.scenario import parse_scenarios
    from pmsm_control.experiments.simulate import simulate
    from pmsm_control.model.params import DriveLimits, MotorParams
    sc = parse_scenarios({'scenarios': [{'name': 's', 'duration': 0.4, 'control_period': Ts,
                                         'speed_ref': [[0.0, 62.831853]],
                                         'load_torque': [[0.0, 0.5]]}]})[0]
    motor, limits = MotorParams(), DriveLimits()
    return simulate(sc, make_controller(controller, PAPER, motor, limits, Ts), motor, limits, 0.03)


def test_status_of_logged_runs_failed_and_ok(tmp_path, capsys):
    from pmsm_control.experiments.metrics import limit_kwargs, run_status
    from pmsm_control.experiments.simulate import COL
    from pmsm_control.model.params import DriveLimits
    runs = {name: _simulated(name) for name in ('pi', 'bntsmc_ftdo')}
    for name, run_ in runs.items():
        write_trace(tmp_path / name, run_.trace)
    code, out, _ = run(capsys, tmp_path / 'pi', tmp_path / 'bntsmc_ftdo', '--json', tmp_path / 'm.json')
    assert code == 0
    rows = {ln.split()[0]: ln.split()[1:] for ln in out.splitlines() if ln.strip()}
    assert rows['status'] == ['TRIPPED', 'OK']
    assert len(rows['response_time_s']) == 1            # the failed log shows no metrics
    assert out.rstrip('\n').splitlines()[-1] == '1 of 2 logs failed'
    logs = {x['name']: x for x in json.loads((tmp_path / 'm.json').read_text())['logs']}
    assert logs['pi']['status'] == 'tripped' and logs['bntsmc_ftdo']['status'] == 'ok'
    # the log's verdict is the simulator trace's (same samples, no voltages in the log)
    tr = runs['pi'].trace
    direct = run_status(*(tr[:, COL[c]] for c in ('t', 'speed_ref', 'speed', 'load_torque',
                                                  'i_d', 'i_q')), **limit_kwargs(DriveLimits()))
    assert logs['pi']['reason'] == direct.reason and direct.status == 'tripped'


def test_status_limits_come_from_the_motor_file_and_the_band_from_options(tmp_path, capsys):
    write_trace(tmp_path / 'pi', _simulated('pi').trace)
    motor = tmp_path / 'motor.yaml'
    motor.write_text('limits:\n  i_max: 10.0\n  i_trip: 60.0\n')   # a drive that trips later
    code, out, _ = run(capsys, tmp_path / 'pi', '--motor', motor, '--json', tmp_path / 'm.json')
    assert code == 0
    doc = json.loads((tmp_path / 'm.json').read_text())
    # ~27 A in the windings and the rotor at rest: stuck beyond the current limit
    assert doc['logs'][0]['status'] == 'saturated', doc['logs'][0]['reason']
    assert doc['settings']['limits']['i_trip'] == 60.0
    # a working log with a 15 r/min offset: out of the default band, in a 20 r/min one
    t, ref, w, load = synthetic()
    write_ours(tmp_path / 'offset', t, ref, w - 15.0 / RPM * (t > 0.3), load)
    code, out, _ = run(capsys, tmp_path / 'offset')
    assert 'NOT_SETTLED' in out
    code, out, _ = run(capsys, tmp_path / 'offset', '--status-band', '20')
    assert code == 0 and out.rstrip('\n').splitlines()[-1] == '0 of 1 logs failed'
    _expect_error(capsys, tmp_path / 'offset', '--status-band', '-1', match='--status-band')
    _expect_error(capsys, tmp_path / 'offset', '--motor', tmp_path / 'nope.yaml',
                  match='no such file')

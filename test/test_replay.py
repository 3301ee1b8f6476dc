"""replay (installed, own process) republishes a log; mcap_recorder records it again."""
from __future__ import annotations

import signal
import time

import numpy as np
from conftest import wait_for
from mcap_helpers import F64_HASH, f64

from pmsm_control.logs.series import read_log
from pmsm_control.logs.writer import BagWriter, TopicInfo, qos_entry

T0 = 1_700_000_000_000_000_000


def make_log(path, n=500, period_ms=2):
    """/speed and /iq every period, /speed_ref twice, /drive/state every period."""
    from rclpy.serialization import serialize_message

    from pmsm_control.nodes import ros_msgs
    with BagWriter(path) as bag:
        for name in ('/speed', '/iq', '/speed_ref'):
            bag.add_topic(TopicInfo(name, 'std_msgs/msg/Float64',
                                    [qos_entry(reliability=1, durability=2)], F64_HASH))
        bag.add_topic(TopicInfo('/drive/state', 'std_msgs/msg/Float64MultiArray',
                                [qos_entry(reliability=1, durability=2)], ''))
        for k in range(n):
            ns = T0 + k * period_ms * 1_000_000
            if k in (0, n // 2):
                bag.write('/speed_ref', ns, f64(10.0 * (k + 1)))
            bag.write('/speed', ns, f64(k))
            bag.write('/iq', ns, f64(-k))
            bag.write('/drive/state', ns, serialize_message(
                ros_msgs.pack_state((k, k * 1e-3, 1.0, 0.0, 0.0, 0.5, 48.0, 0.0))))
    return n


def record_replay(spawn, tmp_path, name, topics, *replay_args):
    rec = spawn('mcap_recorder', '--ros-args', '-p', f'output:={tmp_path / name}',
                '-p', f'topics:=[{", ".join(topics)}]')
    rep = spawn('replay', str(tmp_path / 'src'), '--wait-for-subscribers', *replay_args)
    rep.popen.wait(120)
    assert rep.popen.returncode == 0, rep.output()
    assert rec.stop() == 0, rec.output()
    return read_log(tmp_path / name), rep


def test_replay_same_counts_order_and_timing(spawn, tmp_path):
    n = make_log(tmp_path / 'src')
    src = read_log(tmp_path / 'src')
    topics = ['/speed', '/iq', '/speed_ref', '/drive/state']
    log, rep = record_replay(spawn, tmp_path, 'again', topics)
    assert log.counts == src.counts == {'/speed': n, '/iq': n, '/speed_ref': 2,
                                        '/drive/state': n}
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(n)]
    assert log.series['/drive/state'].values[:, 0].tolist() == [float(k) for k in range(n)]
    assert log.types['/drive/state'] == 'std_msgs/msg/Float64MultiArray'
    # Recorded timing: replay never publishes early, so the span is at least the
    # original's (1 s); the spacing follows the 2 ms period on average.
    t = log.series['/speed'].t_ns
    span = (t[-1] - t[0]) * 1e-9
    assert span >= 0.95 * (n - 1) * 2e-3, span
    assert np.median(np.diff(t)) * 1e-6 > 1.0


def test_replay_rate_offset_and_topic_filter(spawn, tmp_path):
    n = make_log(tmp_path / 'src')
    log, _ = record_replay(spawn, tmp_path, 'fast', ['/speed', '/iq', '/speed_ref'],
                           '--rate', '2', '--start-offset', '0.5',
                           '--topics', '/speed,/speed_ref')
    # Offset 0.5 s of a 2 ms log: from message 250 on; /iq filtered out.
    assert log.counts == {'/speed': n - 250, '/speed_ref': 1}
    assert log.series['/speed'].values[0] == 250.0
    t = log.series['/speed'].t_ns
    assert (t[-1] - t[0]) * 1e-9 >= 0.95 * (n - 251) * 2e-3 / 2


def test_replay_loop_until_stopped(spawn, tmp_path):
    make_log(tmp_path / 'src', n=100)
    out = tmp_path / 'loop'
    rec = spawn('mcap_recorder', '--ros-args', '-p', f'output:={out}',
                '-p', 'topics:=[/speed]')
    rep = spawn('replay', str(tmp_path / 'src'), '--loop', '--wait-for-subscribers',
                '--topics', '/speed')
    # One pass is 0.2 s; stop once the replay said it started and a few passes ran.
    wait_for(lambda: 'replaying' in rep.output(), 60, what='replay start')
    time.sleep(1.5)
    assert rep.stop(signal.SIGINT) == 0, rep.output()
    assert rec.stop() == 0
    values = read_log(out).series['/speed'].values
    assert len(values) > 100 and values[0] == 0.0 and values[100] == 0.0   # started over


def test_replay_bad_log_is_one_error_line(spawn, tmp_path):
    (tmp_path / 'x.mcap').write_text('nope')
    rep = spawn('replay', str(tmp_path / 'x.mcap'))
    rep.popen.wait(60)
    assert rep.popen.returncode == 2
    assert [ln for ln in rep.output().splitlines() if ln.startswith('error:')] == [
        f'error: {tmp_path / "x.mcap"}: not an MCAP file (no MCAP magic at the start)']

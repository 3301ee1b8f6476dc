"""replay (installed, own process) republishes a log; mcap_recorder records it again.

The timing is checked on replay's own record of what it did (--schedule): each
message's deadline against (t_i - t_0) / rate exactly (both a replay that is too
fast and one that is too slow fail), and no message published before its deadline.
What the recorder received checks the content and order, not the time.
"""
from __future__ import annotations

import csv
import signal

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
                ros_msgs.pack_state((k, k * 1e-3, 1.0, 0.0, 0.0, 0.5, 48.0, 0.0, k - 1))))
    return n


def read_schedule(path) -> list[dict]:
    """replay --schedule's rows, numbers as int."""
    with open(path, newline='') as f:
        return [{k: (v if k == 'topic' else int(v)) for k, v in row.items()}
                for row in csv.DictReader(f)]


def check_schedule(rows, rate):
    """Each pass: deadlines exactly (t_i - t_0) / rate after the first (rounded to the
    ns), in log order, and no message published before its deadline."""
    assert rows
    for p in sorted({r['pass'] for r in rows}):
        part = [r for r in rows if r['pass'] == p]
        t0, d0 = part[0]['log_time_ns'], part[0]['deadline_ns']
        for r in part:
            want = (r['log_time_ns'] - t0) / rate
            assert abs((r['deadline_ns'] - d0) - want) <= 1.0, (r, want)
            assert r['published_ns'] >= r['deadline_ns'], r
        times = [r['log_time_ns'] for r in part]
        assert times == sorted(times)


def record_replay(spawn, tmp_path, name, topics, *replay_args):
    rec = spawn('mcap_recorder', '--ros-args', '-p', f'output:={tmp_path / name}',
                '-p', f'topics:=[{", ".join(topics)}]')
    schedule = tmp_path / f'{name}-schedule.csv'
    rep = spawn('replay', str(tmp_path / 'src'), '--wait-for-subscribers',
                '--schedule', str(schedule), *replay_args)
    rep.popen.wait(120)
    assert rep.popen.returncode == 0, rep.output()
    assert rec.stop() == 0, rec.output()
    return read_log(tmp_path / name), read_schedule(schedule)


def test_replay_same_counts_order_and_timing(spawn, tmp_path):
    n = make_log(tmp_path / 'src')
    src = read_log(tmp_path / 'src')
    topics = ['/speed', '/iq', '/speed_ref', '/drive/state']
    log, rows = record_replay(spawn, tmp_path, 'again', topics)
    assert log.counts == src.counts == {'/speed': n, '/iq': n, '/speed_ref': 2,
                                        '/drive/state': n}
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(n)]
    assert log.series['/drive/state'].values[:, 0].tolist() == [float(k) for k in range(n)]
    assert log.types['/drive/state'] == 'std_msgs/msg/Float64MultiArray'
    # The recorded timing, at rate 1: message k of each topic due k * 2 ms after the first.
    assert len(rows) == sum(src.counts.values())
    check_schedule(rows, rate=1.0)
    speed = [r for r in rows if r['topic'] == '/speed']
    assert speed[-1]['deadline_ns'] - rows[0]['deadline_ns'] == (n - 1) * 2_000_000


def test_replay_rate_offset_and_topic_filter(spawn, tmp_path):
    n = make_log(tmp_path / 'src')
    log, rows = record_replay(spawn, tmp_path, 'fast', ['/speed', '/iq', '/speed_ref'],
                              '--rate', '2', '--start-offset', '0.5',
                              '--topics', '/speed,/speed_ref')
    # Offset 0.5 s of a 2 ms log: from message 250 on; /iq filtered out.
    assert log.counts == {'/speed': n - 250, '/speed_ref': 1}
    assert log.series['/speed'].values[0] == 250.0
    assert {r['topic'] for r in rows} == {'/speed', '/speed_ref'} and len(rows) == n - 249
    assert rows[0]['log_time_ns'] == T0 + 250 * 2_000_000
    # Rate 2: the 2 ms log spacing is 1 ms of replay (a replay at rate 1 would be 2 ms,
    # one at rate 4 0.5 ms: both fail here).
    check_schedule(rows, rate=2.0)
    assert rows[-1]['deadline_ns'] - rows[0]['deadline_ns'] == (n - 251) * 1_000_000


def test_replay_loop_until_stopped(spawn, tmp_path):
    make_log(tmp_path / 'src', n=100)
    out = tmp_path / 'loop'
    rec = spawn('mcap_recorder', '--ros-args', '-p', f'output:={out}',
                '-p', 'topics:=[/speed]')
    schedule = tmp_path / 'loop-schedule.csv'
    rep = spawn('replay', str(tmp_path / 'src'), '--loop', '--wait-for-subscribers',
                '--topics', '/speed', '--schedule', str(schedule))
    # One pass is 0.2 s; stop once the third pass has begun (its rows in the schedule).
    wait_for(lambda: schedule.exists() and '\n2,' in schedule.read_text(), 120,
             what='a third pass of the loop')
    assert rep.stop(signal.SIGINT) == 0, rep.output()
    assert rec.stop() == 0
    values = read_log(out).series['/speed'].values
    assert len(values) > 200 and values[0] == 0.0 and values[100] == 0.0   # started over
    assert values[:200].tolist() == [float(k % 100) for k in range(200)]
    rows = read_schedule(schedule)
    check_schedule(rows, rate=1.0)
    for p in (1, 2):          # each pass starts after the one before has ended
        prev = [r for r in rows if r['pass'] == p - 1]
        assert next(r for r in rows if r['pass'] == p)['deadline_ns'] >= prev[-1]['published_ns']


def test_replay_unwritable_schedule_is_one_error_line(spawn, tmp_path):
    make_log(tmp_path / 'src', n=10)
    rep = spawn('replay', str(tmp_path / 'src'), '--schedule', str(tmp_path / 'no' / 'x.csv'))
    rep.popen.wait(60)
    assert rep.popen.returncode == 2
    errors = [ln for ln in rep.output().splitlines() if ln.startswith('error:')]
    assert len(errors) == 1 and errors[0].startswith('error: --schedule: ') \
        and 'No such file or directory' in errors[0], rep.output()


def test_replay_clock_gives_a_sim_time_recorder_the_log_times(spawn, tmp_path):
    """``replay --clock``: /clock carries the log time being played; a recorder with
    use_sim_time stamps the replayed messages with it, so the new log has the old
    log's times (to within the clock's tick), not the wall time of the replay."""
    n = make_log(tmp_path / 'src')
    rec = spawn('mcap_recorder', '--ros-args', '-p', f'output:={tmp_path / "sim"}',
                '-p', 'topics:=[/speed]', '-p', 'use_sim_time:=true')
    rep = spawn('replay', str(tmp_path / 'src'), '--wait-for-subscribers', '--topics',
                '/speed', '--clock', '100')
    assert rep.popen.wait(120) == 0, rep.output()
    assert rec.stop() == 0, rec.output()
    got = read_log(tmp_path / 'sim').series['/speed']
    assert len(got.t_ns) == n
    orig = T0 + got.values.astype(np.int64) * 2_000_000      # message k was logged at T0 + 2k ms
    lag = orig - got.t_ns
    # On the log's time base: never ahead of a message's own time (by more than a message
    # overtaken by the next tick), typically within the 10 ms tick behind it (a stalled
    # process on a loaded machine ticks late: the median, not the worst case).
    assert T0 <= got.t_ns[0] and got.t_ns[-1] <= orig[-1] and np.all(np.diff(got.t_ns) >= 0)
    assert lag.min() >= -2_000_000 and np.median(lag) <= 10_000_000, lag


def test_replay_bad_log_is_one_error_line(spawn, tmp_path):
    (tmp_path / 'x.mcap').write_text('nope')
    rep = spawn('replay', str(tmp_path / 'x.mcap'))
    rep.popen.wait(60)
    assert rep.popen.returncode == 2
    assert [ln for ln in rep.output().splitlines() if ln.startswith('error:')] == [
        f'error: {tmp_path / "x.mcap"}: not an MCAP file (no MCAP magic at the start)']

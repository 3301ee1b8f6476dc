#!/usr/bin/env python3
"""MCAP recording figures, each beside a baseline measured in the same run.

    tools/run-local .venv/bin/python benchmarks/bench_mcap.py [--duration 60]
        [--log-minutes 10] [--parts drops,throughput,analyze]

1. Drops: the installed ``mcap_recorder`` (own process, default topic set) against
   test/mcap_publisher.py (own process) publishing the 9 default topics at 1 kHz for
   ``--duration`` s with the production QoS of nodes/ros_msgs.py (keep-last 1 on
   /drive/*, 10 on setpoints, 100 on /speed...). Published vs recorded per topic;
   target 0 dropped. Also the recorder's CPU time per message (from /proc) and the
   message rate that CPU figure allows.
2. Write throughput (no ROS): messages per second through logs/writer.BagWriter
   (zstd chunks, indexes) vs ``mcap.writer.Writer`` (the mcap package, same messages,
   same compression, same chunk size) as the baseline.
3. analyze on a ``--log-minutes`` 1 kHz log of the default topic set: wall time of
   logs/analyze.analyze_log (read, decode, trace, metrics) vs the baseline of merely
   iterating the messages with rosbags' AnyReader (no deserialization).
Figures vary with the machine's load: compare the ratios, not the absolute times.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pmsm_control.logs.writer import BagWriter, TopicInfo, qos_entry  # noqa: E402

F64 = 'std_msgs/msg/Float64'
ARR = 'std_msgs/msg/Float64MultiArray'
DEFAULT = [('/speed', F64), ('/d1_hat', F64), ('/iq', F64), ('/speed_ref', F64),
           ('/id', F64), ('/drive/state', ARR), ('/drive/command', ARR),
           ('/load_torque', F64)]


def _cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def bench_drops(duration: float, tmp: Path) -> None:
    install = Path(os.environ.get('PMSM_INSTALL_BASE', REPO / 'install'))
    exe = install / 'pmsm_control' / 'lib' / 'pmsm_control' / 'mcap_recorder'
    if not exe.exists():
        print(f'1. drops: skipped ({exe} not built: make build)')
        return
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_LOG_DIR=str(tmp / 'ros_log'))
    env.setdefault('ROS_DOMAIN_ID', str(60 + os.getpid() % 40))
    bag = tmp / 'drops'
    rec = subprocess.Popen([str(exe), '--ros-args', '-p', f'output:={bag}'], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cpu0 = _cpu_s(rec.pid)
    pub = subprocess.run([sys.executable, str(REPO / 'test' / 'mcap_publisher.py'),
                          '--count', str(int(duration * 1000)), '--rate', '1000'],
                         env=env, capture_output=True, text=True, timeout=duration + 120)
    time.sleep(0.5)
    cpu = _cpu_s(rec.pid) - cpu0
    rec.send_signal(signal.SIGINT)
    rec.wait(60)
    if pub.returncode != 0:
        print(f'1. drops: publisher failed: {pub.stderr.strip()[-300:]}')
        return
    published = json.loads(pub.stdout.strip().splitlines()[-1])
    from pmsm_control.logs.series import read_log
    recorded = read_log(bag, topics=()).counts
    total_pub, total_rec = sum(published.values()), sum(recorded.values())
    print(f'1. drops at 1 kHz for {duration:g} s, production QoS (recorder rc {rec.returncode})')
    for topic, n in published.items():
        print(f'   {topic:16s} published {n:7d}  recorded {recorded.get(topic, 0):7d}  '
              f'dropped {n - recorded.get(topic, 0)}')
    print(f'   total            published {total_pub:7d}  recorded {total_rec:7d}  '
          f'dropped {total_pub - total_rec}')
    print(f'   {pub.stderr.strip().splitlines()[-1]}')
    per_msg = cpu / max(total_rec, 1)
    print(f'   recorder CPU {cpu:.2f} s = {per_msg * 1e6:.1f} us/message '
          f'(one core would carry {1 / per_msg:,.0f} messages/s; this load is '
          f'{total_rec / duration:,.0f}/s)')


def _payloads():
    from rclpy.serialization import serialize_message

    from pmsm_control.nodes import ros_msgs
    f64 = b'\x00\x01\x00\x00' + struct.pack('<d', 1.2345)
    state = serialize_message(ros_msgs.pack_state((1, 2, 3, 4, 5, 6, 7, 8)))
    command = serialize_message(ros_msgs.pack_command((1, 2, 3, 4, 5)))
    return {'/drive/state': state, '/drive/command': command}, f64


def bench_throughput(tmp: Path, n_steps: int = 20000) -> None:
    from mcap.writer import CompressionType, Writer
    arrays, f64 = _payloads()
    data = [(topic, arrays.get(topic, f64)) for topic, _ in DEFAULT]
    n = n_steps * len(data)

    bag = BagWriter(tmp / 'tput')
    for topic, kind in DEFAULT:
        bag.add_topic(TopicInfo(topic, kind, [qos_entry()], ''))
    t = time.perf_counter()
    ns = 1_700_000_000_000_000_000
    for k in range(n_steps):
        for topic, payload in data:
            bag.write(topic, ns + k * 1_000_000, payload)
    bag.close()
    ours = n / (time.perf_counter() - t)

    from pmsm_control.logs.msgdefs import msg_definition
    w = Writer(io.BytesIO(), chunk_size=768 * 1024, compression=CompressionType.ZSTD)
    w.start('ros2', 'bench')
    ids = {}
    for topic, kind in DEFAULT:
        sid = w.register_schema(kind, 'ros2msg', msg_definition(kind).encode())
        ids[topic] = w.register_channel(topic, 'cdr', sid, {})
    t = time.perf_counter()
    for k in range(n_steps):
        for topic, payload in data:
            w.add_message(ids[topic], ns + k * 1_000_000, payload, ns + k * 1_000_000, k)
    w.finish()
    base = n / (time.perf_counter() - t)
    print(f'2. write throughput, {n} messages (default topic mix), zstd, no ROS')
    print(f'   BagWriter          {ours:12,.0f} messages/s')
    print(f'   mcap.writer.Writer {base:12,.0f} messages/s (baseline)  ratio {ours / base:.1f}x')


def bench_analyze(minutes: float, tmp: Path) -> None:
    import math

    from pmsm_control.logs.analyze import analyze_log
    arrays, f64 = _payloads()
    n = int(minutes * 60 * 1000)
    bag = BagWriter(tmp / 'long')
    for topic, kind in DEFAULT:
        bag.add_topic(TopicInfo(topic, kind, [qos_entry()], ''))
    ns = 1_700_000_000_000_000_000
    t = time.perf_counter()
    pack = struct.Struct('<d').pack
    for k in range(n):
        tk = ns + k * 1_000_000
        ref = 62.83 if (k // 5000) % 2 else 31.4   # a setpoint step every 5 s
        for topic, _ in DEFAULT:
            if topic == '/speed':
                payload = b'\x00\x01\x00\x00' + pack(ref + math.sin(k * 1e-3))
            elif topic == '/speed_ref':
                payload = b'\x00\x01\x00\x00' + pack(ref)
            else:
                payload = arrays.get(topic, f64)
            bag.write(topic, tk, payload)
        if k % 250 == 0:
            bag.flush()
    bag.close()
    gen = time.perf_counter() - t
    size = sum(f.stat().st_size for f in (tmp / 'long').glob('*.mcap'))
    t = time.perf_counter()
    result = analyze_log(str(tmp / 'long'))
    ours = time.perf_counter() - t
    # Baseline: rosbags' AnyReader iterating every message (no deserialization), the
    # fastest independent Python reader here (the mcap package's readers took 27-49
    # us per message on a 1-minute log and far more on this one).
    from rosbags.highlevel import AnyReader
    total = sum(result['counts'].values())
    t = time.perf_counter()
    count = 0
    with AnyReader([tmp / 'long']) as reader:
        for _ in reader.messages():
            count += 1
    base = time.perf_counter() - t
    print(f'3. analyze on a {minutes:g}-minute 1 kHz log: {total:,} messages, '
          f'{size / 1e6:.1f} MB (written in {gen:.1f} s)')
    print(f'   analyze_log (read+decode+metrics) {ours:7.2f} s '
          f'({total / ours:,.0f} messages/s)')
    print(f'   rosbags AnyReader, iterate only   {base:7.2f} s (baseline, {count:,} messages)'
          f'  ratio {ours / base:.2f}')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=60.0, help='drop test length [s]')
    ap.add_argument('--log-minutes', type=float, default=10.0, help='analyze log length')
    ap.add_argument('--parts', default='drops,throughput,analyze',
                    help='comma-separated subset of drops,throughput,analyze')
    args = ap.parse_args()
    parts = set(args.parts.split(','))
    tmp = Path(tempfile.mkdtemp(prefix='bench_mcap_'))
    try:
        if 'drops' in parts:
            bench_drops(args.duration, tmp)
        if 'throughput' in parts:
            bench_throughput(tmp)
        if 'analyze' in parts:
            bench_analyze(args.log_minutes, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())

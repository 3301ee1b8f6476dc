"""Test/benchmark publisher: every recorder topic at a fixed rate, exact counts.

Run as its own process (the installed ROS environment): publishes ``--count``
messages on each of /speed, /iq, /id, /d1_hat, /speed_ref, /load_torque (Float64),
/drive/state, /drive/command (Float64MultiArray, drive_interface layout) at
``--rate`` Hz and /diagnostics at 1 Hz, with the QoS of nodes/ros_msgs.py. It waits
until every topic has ``--subscribers`` matched subscriptions, publishes on absolute
deadlines (no drift), waits until reliable readers acknowledged everything, then
prints one JSON line {topic: published count} and exits. Message k carries the value
k (state/command: seq = k), so a reader can check order and completeness.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration

from pmsm_control.nodes import ros_msgs

FLOAT_TOPICS = {'/speed': ros_msgs.OPERATOR_QOS, '/iq': ros_msgs.OPERATOR_QOS,
                '/id': ros_msgs.OPERATOR_QOS, '/d1_hat': ros_msgs.OPERATOR_QOS,
                '/speed_ref': ros_msgs.SETPOINT_QOS, '/load_torque': ros_msgs.SETPOINT_QOS}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--count', type=int, default=1000)
    ap.add_argument('--subscribers', type=int, default=1)
    ap.add_argument('--topics', default='all')
    ap.add_argument('--timeout', type=float, default=60.0)
    ap.add_argument('--depth', type=int, default=0,
                    help='reliable keep-last depth for every publisher (0: the QoS of '
                         'ros_msgs.py, e.g. depth 1 on /drive/state)')
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node('mcap_test_publisher')
    from std_msgs.msg import Float64, Float64MultiArray
    wanted = None if args.topics == 'all' else set(args.topics.split(','))
    deep = ros_msgs._qos(args.depth) if args.depth else None
    pubs = {}
    for topic, qos in FLOAT_TOPICS.items():
        pubs[topic] = node.create_publisher(Float64, topic, deep or qos)
    pubs['/drive/state'] = node.create_publisher(Float64MultiArray, '/drive/state',
                                                 deep or ros_msgs.LOOP_QOS)
    pubs['/drive/command'] = node.create_publisher(Float64MultiArray, '/drive/command',
                                                   deep or ros_msgs.LOOP_QOS)
    pubs['/diagnostics'] = node.create_publisher(DiagnosticArray, '/diagnostics',
                                                 deep or ros_msgs.DIAGNOSTICS_QOS)
    if wanted is not None:
        for topic in list(pubs):
            if topic not in wanted:
                node.destroy_publisher(pubs.pop(topic))
    deadline = time.monotonic() + args.timeout
    while any(p.get_subscription_count() < args.subscribers for p in pubs.values()):
        if time.monotonic() > deadline:
            print('error: subscribers did not match in time', file=sys.stderr)
            return 1
        time.sleep(0.01)
    counts = {t: 0 for t in pubs}
    dt, t0 = 1.0 / args.rate, time.monotonic() + 0.05
    msg = Float64()
    every = max(1, int(round(args.rate)))
    late_max, late_10ms = 0.0, 0
    for k in range(args.count):
        delay = t0 + k * dt - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif -delay > 0.01:       # behind schedule: this tick goes out in a catch-up burst
            late_10ms += 1
        late_max = max(late_max, -delay)
        msg.data = float(k)
        for topic in FLOAT_TOPICS:
            if topic in pubs:
                pubs[topic].publish(msg)
                counts[topic] += 1
        if '/drive/state' in pubs:
            pubs['/drive/state'].publish(ros_msgs.pack_state((k, k * dt, 1.0, 0.5, 0.0, 0.1,
                                                              48.0, 0.0, k - 1)))
            counts['/drive/state'] += 1
        if '/drive/command' in pubs:
            pubs['/drive/command'].publish(ros_msgs.pack_command((k, k * dt, 0.0, 1.0, 1.0)))
            counts['/drive/command'] += 1
        if '/diagnostics' in pubs and k % every == 0:
            diag = DiagnosticArray()
            diag.status = [DiagnosticStatus(level=b'\x00', name='mcap_test_publisher',
                                            message='ok',
                                            values=[KeyValue(key='k', value=str(k))])]
            pubs['/diagnostics'].publish(diag)
            counts['/diagnostics'] += 1
    for p in pubs.values():
        p.wait_for_all_acked(Duration(seconds=10))
    print(f'publisher: max lateness {late_max * 1e3:.1f} ms, {late_10ms} ticks more than '
          '10 ms late (published in catch-up bursts)', file=sys.stderr)
    print(json.dumps(counts), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""How long a publisher keeps counting a SIGKILLed subscriber: the Fast DDS lease of
the participants, measured with two real rclpy processes (test_fastdds_profile.py,
benchmarks/bench_rediscovery.py). No ROS import here: the processes get it."""
from __future__ import annotations

import os
import signal
import subprocess
import sys

PUBLISHER = r'''
import sys, time, rclpy
from std_msgs.msg import Float64
rclpy.init()
n = rclpy.create_node('lease_publisher')
pub = n.create_publisher(Float64, '/lease_probe', 10)
t0 = time.monotonic()
while pub.get_subscription_count() == 0 and time.monotonic() - t0 < 60:
    rclpy.spin_once(n, timeout_sec=0.05)
print('matched', flush=True)
sys.stdin.readline()                          # the subscriber is killed now
t_kill = time.monotonic()
while pub.get_subscription_count() > 0 and time.monotonic() - t_kill < 30:
    rclpy.spin_once(n, timeout_sec=0.05)
print('gone_after', time.monotonic() - t_kill, flush=True)
'''

SUBSCRIBER = r'''
import rclpy
from std_msgs.msg import Float64
rclpy.init()
n = rclpy.create_node('lease_subscriber')
n.create_subscription(Float64, '/lease_probe', lambda m: None, 10)
rclpy.spin(n)
'''


def seconds_to_drop_a_killed_subscriber(env: dict) -> float:
    """Start a publisher and a subscriber with ``env`` (it must keep discovery on
    loopback), SIGKILL the subscriber once matched; the seconds until the publisher no
    longer counts it (30: still counted then)."""
    pub = subprocess.Popen([sys.executable, '-c', PUBLISHER], env=env, text=True,
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    sub = subprocess.Popen([sys.executable, '-c', SUBSCRIBER], env=env)
    try:
        line = pub.stdout.readline().strip()
        if line != 'matched':
            raise RuntimeError(f'publisher: {line!r} instead of matched')
        os.kill(sub.pid, signal.SIGKILL)
        sub.wait(10)
        pub.stdin.write('killed\n')
        pub.stdin.flush()
        word, seconds = pub.stdout.readline().split()
        if word != 'gone_after':
            raise RuntimeError(f'publisher: {word!r} instead of gone_after')
        return float(seconds)
    finally:
        for p in (pub, sub):
            if p.poll() is None:
                p.kill()
            p.wait(10)

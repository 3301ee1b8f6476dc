"""config/fastdds_fast_rediscovery.xml: a killed node's participant is dropped after
its 3 s lease, not Fast DDS's default 20 s (docs/soak.md "Restarts and discovery").

Two real rclpy processes with the profile: a publisher, and a subscriber that is
SIGKILLed; the publisher must stop counting the dead subscriber well before the
default lease would let it (measured: 1.9 s with the profile, 19.7 s without).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET

from conftest import import_required

from pmsm_control.config_files import package_config

PROFILE = package_config('fastdds_fast_rediscovery.xml')
NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}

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


def test_profile_sets_a_3_s_lease_and_a_quarter_second_announcement():
    root = ET.parse(PROFILE).getroot()
    (part,) = root.findall('p:participant', NS)
    assert part.get('is_default_profile') == 'true'
    disc = part.find('p:rtps/p:builtin/p:discovery_config', NS)

    def seconds(tag):
        e = disc.find(f'p:{tag}', NS)
        return int(e.findtext('p:sec', namespaces=NS)) + \
            int(e.findtext('p:nanosec', namespaces=NS)) * 1e-9

    assert seconds('leaseDuration') == 3.0 and seconds('leaseAnnouncement') == 0.25


def test_a_killed_subscriber_is_dropped_within_the_profiles_lease(ros_env):
    import_required('rclpy')
    env = dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE))
    pub = subprocess.Popen([sys.executable, '-c', PUBLISHER], env=env, text=True,
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    sub = subprocess.Popen([sys.executable, '-c', SUBSCRIBER], env=env)
    try:
        assert pub.stdout.readline().strip() == 'matched'
        os.kill(sub.pid, signal.SIGKILL)
        sub.wait(10)
        pub.stdin.write('killed\n')
        pub.stdin.flush()
        word, seconds = pub.stdout.readline().split()
        assert word == 'gone_after'
        # the lease is 3 s; the default's 20 s would be far beyond this
        assert float(seconds) < 10.0, seconds
    finally:
        for p in (pub, sub):
            if p.poll() is None:
                p.kill()
            p.wait(10)

"""config/fastdds_fast_rediscovery.xml: a killed node's participant is dropped after
its 3 s lease, not Fast DDS's default 20 s (docs/soak.md "Restarts and discovery").

Two real rclpy processes with the profile: a publisher, and a subscriber that is
SIGKILLed; the publisher must stop counting the dead subscriber well before the
default lease would let it (benchmarks/bench_rediscovery.py measures both).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from conftest import import_required
from lease_probe import seconds_to_drop_a_killed_subscriber

from pmsm_control.config_files import package_config

PROFILE = package_config('fastdds_fast_rediscovery.xml')
NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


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
    seconds = seconds_to_drop_a_killed_subscriber(
        dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE)))
    # the lease is 3 s; the default's 20 s would be far beyond this
    assert seconds < 10.0, seconds

#!/usr/bin/env python3
"""How long a killed node stays "discovered": Fast DDS's default lease against
config/fastdds_fast_rediscovery.xml, in one run (docs/soak.md "Restarts and discovery").

    tools/run-local .venv/bin/python benchmarks/bench_rediscovery.py [--rounds 2]

Two real rclpy processes, a publisher and a subscriber; the subscriber is SIGKILLed
once matched, and the publisher counts the seconds until it no longer counts it: the
killed participant's lease, the time a restarted node's peers may keep the dead one
(a restarted drive_bridge got no /drive/command for that long in the soak). Printed
for the default and the profile, alternating, with their ratio.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))

from lease_probe import seconds_to_drop_a_killed_subscriber  # noqa: E402

from pmsm_control.bringup.processes import child_env  # noqa: E402
from pmsm_control.config_files import package_config  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rounds', type=int, default=2)
    args = p.parse_args()
    profile = str(package_config('fastdds_fast_rediscovery.xml'))
    print(f'load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs')
    with tempfile.TemporaryDirectory(prefix='bench_rediscovery-') as d:
        base = child_env({'ROS_LOG_DIR': d})
        base.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
        for r in range(args.rounds):
            default = seconds_to_drop_a_killed_subscriber(base)
            fast = seconds_to_drop_a_killed_subscriber(
                dict(base, FASTRTPS_DEFAULT_PROFILES_FILE=profile))
            print(f'round {r + 1}: killed subscriber dropped after {default:.2f} s '
                  f'(Fast DDS default), {fast:.2f} s (fastdds_fast_rediscovery.xml): '
                  f'{default / fast:.1f}x sooner', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())

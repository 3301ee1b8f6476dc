"""Two axes on one CAN bus: distinct node IDs share it, a node ID in use is refused.

A python-can-remote bus with axis 0 running (motor_sim node 0 in lockstep, its
drive_bridge node 0 holding it disabled: both keep sending). A second motor_sim and a
second drive_bridge with node ID 0 hear those frames during their start-up check and
exit 2 with one line that names the node ID and the frame; they sent nothing, so axis
0's inverter saw no command from them. The same two with node ID 1 start and run.
"""
from __future__ import annotations

import json
import time

import pytest

from conftest import wait_for
from pmsm_control.bringup.processes import Bringup, child_env


@pytest.fixture
def bus(tmp_path):
    env = child_env({'ROS_LOG_DIR': str(tmp_path / 'ros_log')})
    with Bringup(tmp_path / 'logs', env) as b:
        url = b.start_can_server()
        yield b, ['-p', 'interface:=remote', '-p', f'channel:={url}'], tmp_path


def _errors(child) -> list[str]:
    return [line for line in child.log_path.read_text().splitlines()
            if line.startswith('error:')]


def test_a_node_id_in_use_is_refused_and_a_free_one_runs(bus):
    b, can, tmp = bus
    check = ['-p', 'node_id_check:=1.0']       # the running axis sends every 0.1 s or more
    sim0 = b.start('motor_sim', '--ros-args', '-r', '__ns:=/axis0', *can, '-p', 'mode:=lockstep',
                   '-p', f'stats_file:={tmp / "axis0.json"}', log_name='sim0')
    br0 = b.start('drive_bridge', '--ros-args', '-r', '__ns:=/axis0', *can, log_name='bridge0')
    # axis 0 is up when its bridge has published a sample (it answers with disables)
    wait_for(lambda: 'open' in br0.log_path.read_text() and
             'lockstep inverter' in sim0.log_path.read_text(), 120, what='axis 0 on the bus')
    sim_dup = b.start('motor_sim', '--ros-args', '-r', '__ns:=/axis1', *can, *check,
                      '-p', 'mode:=lockstep', log_name='sim_dup')
    br_dup = b.start('drive_bridge', '--ros-args', '-r', '__ns:=/axis1', *can, *check,
                     log_name='bridge_dup')
    assert sim_dup.popen.wait(120) == 2
    assert br_dup.popen.wait(120) == 2
    (e_sim,), (e_br,) = _errors(sim_dup), _errors(br_dup)
    assert 'node_id: 0: another inverter already sends' in e_sim and '0x120' in e_sim, e_sim
    assert 'node_id 0: another controller already sends DriveCommand (0x110)' in e_br, e_br
    assert 'distinct node IDs' in e_sim and 'distinct node IDs' in e_br
    # node ID 1 on the same bus: both start and stay up
    sim1 = b.start('motor_sim', '--ros-args', '-r', '__ns:=/axis1', *can, *check,
                   '-p', 'node_id:=1', '-p', 'mode:=lockstep',
                   '-p', f'stats_file:={tmp / "axis1.json"}', log_name='sim1')
    br1 = b.start('drive_bridge', '--ros-args', '-r', '__ns:=/axis1', *can, *check,
                  '-p', 'node_id:=1', log_name='bridge1')
    wait_for(lambda: 'open' in br1.log_path.read_text() and
             'lockstep inverter' in sim1.log_path.read_text(), 120, what='axis 1 up')
    time.sleep(1.0)          # past the line: the node's own signal handlers are installed
    for c in (sim0, br0, sim1, br1):
        assert c.alive(), c.tail()
    assert b.stop('bridge1') == 0 and b.stop('sim1') == 0
    assert b.stop('bridge0') == 0 and b.stop('sim0') == 0
    s0 = json.loads((tmp / 'axis0.json').read_text())
    s1 = json.loads((tmp / 'axis1.json').read_text())
    # each inverter took its own bridge's commands only; the other axis's are other frames
    assert s0['commands'] > 0 and s1['commands'] > 0, (s0, s1)
    assert s0['other_frames'] > 0 and s1['other_frames'] > 0, (s0, s1)
    assert s0['invalid_frames'] == 0 and s1['invalid_frames'] == 0

"""The installed nodes under a namespace (``--ros-args -r __ns:=/axis0``).

motor_sim (lockstep without a hold point), drive_bridge, speed_controller and
mcap_recorder, each in its own process on one python-can-remote bus, all started
with ``-r __ns:=/axis0`` and no topic remapping. This test's node stays in the root
namespace: it sets /axis0/speed_ref, sees /axis0/speed follow, calls the bridge's
/axis0/drive_bridge/disable service, and finds none of the loop topics in the root
namespace. The recorder's default topic list resolves in its namespace (its bag has
/axis0/speed, ... and the absolute /diagnostics, whose status names carry the
namespace; /axis0/load_torque has no publisher here, so it is not in the bag).
"""
from __future__ import annotations

import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from conftest import wait_for
from pmsm_control.bringup.processes import Bringup, child_env
from pmsm_control.logs.series import read_log
from pmsm_control.nodes.ros_msgs import OPERATOR_QOS, SETPOINT_QOS

NS = '/axis0'
LOOP_TOPICS = ('speed_ref', 'load_torque', 'drive/state', 'drive/command', 'speed', 'iq', 'id',
               'd1_hat', 'motor_sim/true_state', 'motor_sim/run_until')


@pytest.fixture
def axis(tmp_path):
    env = child_env({'ROS_LOG_DIR': str(tmp_path / 'ros_log')})
    with Bringup(tmp_path / 'logs', env) as b:
        url = b.start_can_server()
        bus = ['-p', 'interface:=remote', '-p', f'channel:={url}']
        ns = ['-r', f'__ns:={NS}']
        b.start('motor_sim', '--ros-args', *ns, *bus, '-p', 'mode:=lockstep',
                '-p', 'lockstep.resend_timeout:=1.0')
        b.start('drive_bridge', '--ros-args', *ns, *bus, '-p', 'command_timeout:=1.0',
                '-p', 'feedback_timeout:=1.0')
        b.start('speed_controller', '--ros-args', *ns, '-p', 'state_timeout:=10.0')
        b.start('mcap_recorder', '--ros-args', *ns, '-p', f'output:={tmp_path / "bag"}')
        yield b, tmp_path / 'bag'


def test_nodes_under_a_namespace_run_the_loop_and_record_it(ros, axis):
    b, bag = axis
    node = rclpy.create_node('namespace_user')        # root namespace
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    speed, diags = [], set()
    ref = node.create_publisher(Float64, f'{NS}/speed_ref', SETPOINT_QOS)
    node.create_subscription(Float64, f'{NS}/speed', lambda m: speed.append(m.data),
                             OPERATOR_QOS)
    node.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda m: diags.update(s.name for s in m.status), 10)

    def spin_until(cond, timeout, what):
        def step():
            b.check_alive()
            ex.spin_once(timeout_sec=0.02)
            return cond()
        wait_for(step, timeout, interval=0.0, what=what)
    try:
        def in_namespace(topic):
            return node.count_publishers(f'{NS}/{topic}') + \
                node.count_subscribers(f'{NS}/{topic}') >= 1
        # every node up: each loop topic in the namespace (discovery takes its time)
        spin_until(lambda: node.count_subscribers(f'{NS}/speed_ref') >= 2 and
                   all(in_namespace(t) for t in LOOP_TOPICS), 120, 'the axis to come up')
        for topic in LOOP_TOPICS:        # and nothing at the root
            assert node.count_publishers(f'/{topic}') == 0, topic
            assert node.count_subscribers(f'/{topic}') == 0, topic
        msg = Float64()
        msg.data = 30.0
        # Published again every 0.5 s until the speed follows: that this node sees the
        # recorder's reader does not mean the recorder has matched this writer yet
        # (discovery is per side), and a setpoint sent before that match is not recorded.
        sent = [float('-inf')]

        def followed():
            if time.monotonic() - sent[0] > 0.5:
                ref.publish(msg)
                sent[0] = time.monotonic()
            return len(speed) > 50 and abs(speed[-1] - 30.0) < 0.5
        spin_until(followed, 120, f'{NS}/speed to follow {NS}/speed_ref to 30 rad/s')
        spin_until(lambda: {'axis0/drive_bridge: CAN drive link', 'axis0/motor_sim: inverter',
                            'axis0/speed_controller: control loop'} <= diags, 30,
                   'the three status names with the namespace on /diagnostics')
        # the bridge's private services resolve under its namespaced name
        client = node.create_client(Trigger, f'{NS}/drive_bridge/disable')
        spin_until(client.service_is_ready, 30, f'{NS}/drive_bridge/disable')
        fut = client.call_async(Trigger.Request())
        spin_until(fut.done, 30, 'the disable answer')
        assert fut.result().success, fut.result().message
        assert node.count_publishers('/speed') == 0 and node.count_subscribers('/speed_ref') == 0
    finally:
        ex.shutdown()
        node.destroy_node()
    assert b.stop('mcap_recorder') == 0
    log = read_log(bag)
    topics = set(log.series)
    expected = {f'{NS}/{t}' for t in ('speed', 'd1_hat', 'iq', 'speed_ref', 'id', 'drive/state',
                                      'drive/command')} | {'/diagnostics'}
    assert expected <= topics, sorted(topics)
    assert not any(t.startswith(('/speed', '/drive/')) for t in topics), sorted(topics)
    assert log.series[f'{NS}/speed'].count > 50

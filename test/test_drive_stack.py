"""drive_stack (nodes/drive_stack.py): the nodes composed in one process, as a process.

The installed drive_stack runs motor_sim, drive_bridge and speed_controller on
python-can's virtual bus, motor_sim in lockstep without a hold point (as fast as the
loop allows, so nothing here depends on the machine's speed). This test is another
ROS process, the user's side: it sets /speed_ref, watches /speed, /drive/state and
/drive/command, changes a gain through /speed_controller's parameter service (and
has a bad one rejected), then stops the stack with SIGINT: exit 0, drive disabled
(motor_sim's stats file), nothing printed as a traceback. Intra-process (default)
and through the topics (--no-intra-process).
"""
from __future__ import annotations

import json
import time

import pytest
import rclpy
import yaml
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray

from conftest import wait_for
from pmsm_control.drive_interface import COMMAND_TOPIC, STATE_TOPIC
from pmsm_control.nodes.ros_msgs import OPERATOR_QOS, SETPOINT_QOS, unpack_command, unpack_state

NODES = 'motor_sim,drive_bridge,speed_controller'


def stack_params(tmp_path, channel: str, **controller) -> str:
    """One parameter file for the three nodes (lockstep, wall-clock watchdogs relaxed)."""
    doc = {'motor_sim': {'ros__parameters': {
               'interface': 'virtual', 'channel': channel, 'mode': 'lockstep',
               'lockstep.run_until': 0.0,        # held until the test releases it
               'realtime_priority': 10,
               'stats_file': str(tmp_path / 'stats.json')}},
           'drive_bridge': {'ros__parameters': {
               'interface': 'virtual', 'channel': channel, 'command_timeout': 30.0,
               'feedback_timeout': 30.0, 'realtime_priority': 10}},
           'speed_controller': {'ros__parameters': {'state_timeout': 10.0, **controller}}}
    path = tmp_path / 'stack.yaml'
    path.write_text(yaml.safe_dump(doc))
    return str(path)


class User:
    """The user's node: setpoint out; speed, drive state and commands in."""

    def __init__(self):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient
        self.node = rclpy.create_node('drive_stack_user')
        self.ref = self.node.create_publisher(Float64, '/speed_ref', SETPOINT_QOS)
        self.run_until = self.node.create_publisher(Float64, '/motor_sim/run_until',
                                                    SETPOINT_QOS)
        self.speed, self.states, self.commands = [], [], []
        # /speed: at most 1000 unread (stay current); the loop topics: every message (a
        # lockstep loop runs faster than this node drains, ros_msgs.py)
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100_000,
                          reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Float64, '/speed', lambda m: self.speed.append(m.data),
                                      OPERATOR_QOS)
        self.node.create_subscription(Float64MultiArray, STATE_TOPIC,
                                      lambda m: self.states.append(unpack_state(m)), deep)
        self.node.create_subscription(Float64MultiArray, COMMAND_TOPIC,
                                      lambda m: self.commands.append(unpack_command(m)), deep)
        self.params = AsyncParameterClient(self.node, 'speed_controller')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def spin_until(self, pred, timeout, what):
        def step():
            self.executor.spin_once(timeout_sec=0.02)
            return pred()
        wait_for(step, timeout, interval=0.0, what=what)

    def quiet(self, seconds: float = 1.0) -> bool:
        """True once no loop message arrived for ``seconds``."""
        count = (len(self.states), len(self.commands))
        if count != getattr(self, '_count', None):
            self._count, self._since = count, time.monotonic()
        return time.monotonic() - self._since > seconds

    def set_ref(self, value: float, pub=None) -> None:
        m = Float64()
        m.data = value
        (pub or self.ref).publish(m)

    def set(self, name, value):
        future = self.params.set_parameters([Parameter(name, value=value)])
        self.spin_until(future.done, 30.0, f'the reply to setting {name}')
        return future.result().results[0]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def user(ros):
    u = User()
    yield u
    u.close()


def near(values, target, tol):
    return bool(values) and abs(values[-1] - target) < tol


@pytest.mark.parametrize('intra', [True, False], ids=['intra-process', 'topics'])
def test_the_composed_loop_tracks_takes_parameters_and_stops_disabled(spawn, user, tmp_path,
                                                                       intra):
    args = ['--nodes', NODES] + ([] if intra else ['--no-intra-process'])
    proc = spawn('drive_stack', *args, '--ros-args', '--params-file',
                 stack_params(tmp_path, f'stack_{intra}'))
    user.spin_until(lambda: user.ref.get_subscription_count() >= 1 and
                    user.run_until.get_subscription_count() >= 1 and
                    user.params.services_are_ready(), 90.0, 'drive_stack to come up')
    user.set_ref(30.0)
    user.set_ref(1e6, user.run_until)             # the inverter clock runs from here
    user.spin_until(lambda: near(user.speed, 30.0, 0.5), 60.0, '/speed to reach 30 rad/s')

    # The loop's topics carry every sample for observers, in both wirings; the
    # direct wiring leaves the bridge without a /drive/command subscription.
    n = user.node
    assert n.count_subscribers(COMMAND_TOPIC) == (1 if intra else 2)
    assert n.count_subscribers(STATE_TOPIC) == (1 if intra else 2)
    user.spin_until(lambda: len(user.commands) > 200 and len(user.states) > 200, 30.0,
                    'loop messages')
    # Hold the inverter clock, so that this node catches up with everything published.
    user.set_ref(0.0, user.run_until)
    user.spin_until(user.quiet, 60.0, 'the loop messages to stop coming')
    seqs = {s.seq for s in user.states}
    answered = [c for c in user.commands if c.enable == 1.0]
    assert answered and all(c.seq in seqs or c.seq < min(seqs) for c in answered[-100:])
    user.set_ref(1e6, user.run_until)             # the clock runs on

    # A live gain change is taken, a bad one rejected with its reason; the loop goes on.
    assert user.set('bntsmc.c1', 60.0).successful
    bad = user.set('bntsmc.c1', -1.0)
    assert not bad.successful and 'bntsmc.c1' in bad.reason, bad.reason
    user.set_ref(40.0)
    user.spin_until(lambda: near(user.speed, 40.0, 0.5), 60.0, '/speed to reach 40 rad/s')

    rc = proc.stop()
    out = proc.output()
    assert rc == 0 and 'Traceback' not in out, out[-3000:]
    stats = json.loads((tmp_path / 'stats.json').read_text())
    assert stats['state'] == 'DISABLED' and stats['unanswered'] == 0, stats
    # SCHED_FIFO for the clock (and the reader): applied, or refused with the reason
    assert stats['realtime_priority'] == 10
    assert stats['priority_error'] is None or 'not permitted' in stats['priority_error']


BAD = [
    (['--nodes', 'speed_controller,lqr'], [], '--nodes'),
    (['--nodes', 'drive_bridge,drive_bridge'], [], '--nodes'),
    (['--nodes', NODES], ['-p', 'speed_controller:bntsmc.c1:=-1.0'], 'bntsmc.c1'),
    (['--nodes', NODES], ['-p', 'motor_sim:mode:=fast'], 'mode'),
    (['--nodes', NODES], ['-p', 'motor_sim:apply_at:=later'], 'apply_at'),
    (['--nodes', NODES, '--cpu', '4096'], [], '--cpu: CPU 4096 is not available'),
    (['--nodes', NODES, '--switch-interval', '0'], [], '--switch-interval'),
    (['--nodes', NODES], ['-p', 'drive_bridge:interface:=udp_multicast'], 'multicast'),
]


@pytest.mark.parametrize('args,ros_args,text', BAD)
def test_bad_input_is_one_line_and_exit_2(spawn, tmp_path, args, ros_args, text):
    proc = spawn('drive_stack', *args, '--ros-args', '--params-file',
                 stack_params(tmp_path, 'bad'), *ros_args)
    proc.popen.wait(120)
    out = proc.output()
    errors = [ln for ln in out.splitlines() if ln.startswith('error:')]
    assert proc.popen.returncode == 2, out[-2000:]
    assert len(errors) == 1 and text in errors[0] and 'Traceback' not in out, out[-2000:]


# ---- simulated time: one source for the whole stack (nodes/stack_clock.py) -------------

def sim_time_params(tmp_path, channel: str, motor_sim: bool) -> str:
    """stack_params with the bridge and the controller on use_sim_time; motor_sim (if
    in the stack) publishing /clock."""
    path = stack_params(tmp_path, channel)
    doc = yaml.safe_load(open(path))
    for name in ('drive_bridge', 'speed_controller'):
        doc[name]['ros__parameters']['use_sim_time'] = True
    if motor_sim:
        doc['motor_sim']['ros__parameters']['publish_clock'] = True
    else:
        del doc['motor_sim']
    with open(path, 'w') as f:
        yaml.safe_dump(doc, f)
    return path


def clock_subscribers(node) -> list[str]:
    return sorted(i.node_name for i in node.get_subscriptions_info_by_topic('/clock'))


def test_with_motor_sim_the_stack_takes_its_time_from_motor_sim_without_a_subscription(
        spawn, user, tmp_path):
    """Every loop message of the bridge (/drive/state) and of the controller
    (/drive/command) carries the simulated time at which motor_sim sent that sample,
    k Ts, though nothing in the stack subscribes to /clock (motor_sim still publishes
    it, for the recorder)."""
    proc = spawn('drive_stack', '--nodes', NODES, '--ros-args', '--params-file',
                 sim_time_params(tmp_path, 'stack_sim_time', motor_sim=True))
    n = user.node
    user.spin_until(lambda: user.ref.get_subscription_count() >= 1 and
                    user.run_until.get_subscription_count() >= 1 and
                    n.count_publishers('/clock') == 1, 90.0, 'drive_stack to come up')
    user.set_ref(30.0)
    user.set_ref(0.5, user.run_until)        # 500 samples, then the clock holds
    user.spin_until(lambda: len(user.states) >= 400 and user.quiet(), 90.0,
                    'the loop to run to its hold point')
    # the graph: one /clock publisher (motor_sim), no subscriber (each node's own
    # TimeSource subscription removed, no shared one either)
    assert n.count_publishers('/clock') == 1
    assert clock_subscribers(n) == []
    ts = 1e-3
    offsets = {round(s.stamp - s.seq * ts, 9) for s in user.states}
    assert len(offsets) == 1, sorted(offsets)[:5]            # every sample at its k Ts
    (offset,) = offsets
    assert abs(offset) < 10 * ts                             # simulated, not wall time
    answered = [c for c in user.commands if c.enable == 1.0]
    assert len(answered) >= 400
    assert {round(c.stamp - c.seq * ts, 9) for c in answered} == {offset}
    rc = proc.stop()
    assert rc == 0 and 'Traceback' not in proc.output(), proc.output()[-3000:]


def test_without_motor_sim_the_stack_shares_one_clock_subscription(spawn, user, tmp_path):
    """/clock from another process (here this test): one subscription in the stack,
    and both nodes' clocks follow it (their /diagnostics stamps)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    proc = spawn('drive_stack', '--nodes', 'drive_bridge,speed_controller', '--ros-args',
                 '--params-file', sim_time_params(tmp_path, 'stack_clock_sub', motor_sim=False))
    n = user.node
    clock = n.create_publisher(Clock, '/clock', 10)
    stamps: dict[str, int] = {}

    def on_diag(msg):
        for status in msg.status:
            stamps[status.name.split(':')[0]] = (msg.header.stamp.sec * 10**9 +
                                                 msg.header.stamp.nanosec)
    n.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    t = Clock()
    t.clock.sec, t.clock.nanosec = 1234, 500_000_000

    def both_on_the_clock():
        clock.publish(t)
        return all(stamps.get(name) == 1_234_500_000_000
                   for name in ('drive_bridge', 'speed_controller'))
    user.spin_until(both_on_the_clock, 90.0, 'both nodes to stamp with the published /clock')
    user.spin_until(lambda: len(clock_subscribers(n)) >= 1, 30.0, 'the /clock subscription')
    assert clock_subscribers(n) == ['drive_bridge']
    rc = proc.stop()
    assert rc == 0 and 'Traceback' not in proc.output(), proc.output()[-3000:]

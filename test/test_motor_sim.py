"""motor_sim as a process on a real python-can-remote bus; this test plays the bridge.

The test speaks the controller side of config/pmsm_drive.dbc over its own remote
bus client: it reads the inverter's feedback and status frames and answers with
DriveCommand frames, as drive_bridge does.
"""
from __future__ import annotations

import json
import time

import pytest

from pmsm_control.drive_can.bus import close_bus, open_bus, to_message
from pmsm_control.drive_can.protocol import Current, DriveProtocol, Motion, Status
from pmsm_control.drive_interface import FAULT_NAMES, DriveState
from pmsm_control.bringup.processes import Bringup, child_env

DISABLED, ENABLED, FAULT = DriveState.DISABLED, DriveState.ENABLED, DriveState.FAULT
PROTO = DriveProtocol()


class Controller:
    """The controller side of the CAN protocol, on its own remote client."""

    def __init__(self, url):
        self.bus = open_bus('remote', url)
        self.counter = 0
        self.status = None
        self.applied = None      # the last sample's applied command counter

    def next_sample(self, timeout=10.0, after=None):
        """(counter, omega, theta, i_d, i_q) of the next complete sample.

        ``after``: skip samples with this counter (a resend of the sample just
        answered, which a loaded machine can provoke).
        """
        motion = None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.bus.recv(0.1)
            if msg is None:
                continue
            f = PROTO.decode(msg.arbitration_id, bytes(msg.data))
            if isinstance(f, Status):
                self.status = f
            elif isinstance(f, Motion):
                motion = f
            elif isinstance(f, Current) and motion and motion.counter == f.counter:
                if f.counter == after:
                    continue
                self.applied = f.applied
                return f.counter, motion.omega, motion.theta, f.i_d, f.i_q
        pytest.fail('no feedback sample from motor_sim')

    def command(self, answers, u_d, u_q, enable=True):
        self.bus.send(to_message(PROTO.encode_command(self.counter, answers % 256, u_d, u_q,
                                                      enable)))
        self.counter = (self.counter + 1) % 256

    def close(self):
        close_bus(self.bus)


@pytest.fixture
def rig(tmp_path):
    """A CAN server and a function starting motor_sim on it with extra parameters."""
    env = child_env({'ROS_LOG_DIR': str(tmp_path / 'ros_log')})
    with Bringup(tmp_path / 'logs', env) as b:
        url = b.start_can_server()
        ctrls = []

        def start(*params, stats=True):
            # generous resend timeout (a loaded machine); a test's own value comes later and wins
            args = ['--ros-args', '-p', 'interface:=remote', '-p', f'channel:={url}',
                    '-p', 'lockstep.resend_timeout:=1.0']
            if stats:
                args += ['-p', f'stats_file:={tmp_path / "stats.json"}']
            for p in params:
                args += ['-p', p]
            child = b.start('motor_sim', *args)
            ctrl = Controller(url)
            ctrls.append(ctrl)
            return child, ctrl
        yield start, b, tmp_path
        for c in ctrls:
            c.close()


def test_lockstep_advances_one_period_per_answer_and_resends(rig):
    start, b, tmp = rig
    child, ctrl = start('mode:=lockstep')
    k, *_ = ctrl.next_sample(30.0)
    assert k == 0 and ctrl.status is not None and ctrl.status.state == DISABLED
    seen = [k]
    for _ in range(20):
        ctrl.command(seen[-1], 0.0, 5.0)
        seen.append(ctrl.next_sample(after=seen[-1])[0])
        # lockstep, next_pwm: the answer to sample k holds over [t_k, t_k+1), and sample
        # k+1 reports that command's own counter as the one applied
        assert ctrl.applied == (ctrl.counter - 1) % 256
    assert seen == list(range(21)), seen      # exactly one period per answer
    assert ctrl.status.state == ENABLED
    # no answer: the same sample comes again after the resend timeout
    assert ctrl.next_sample()[0] == 20
    child.stop()
    stats = json.loads((tmp / 'stats.json').read_text())
    assert stats['periods'] == 20 and stats['resends'] >= 1 and stats['mode'] == 'lockstep', stats


def test_current_trip_latches_until_disable_enable(rig):
    start, b, _ = rig
    child, ctrl = start('mode:=lockstep', 'i_trip:=2.0')
    k = ctrl.next_sample(30.0)[0]
    ctrl.command(k, 0.0, 30.0)                 # ~9 A/ms into the standing motor
    k, *_, i_q = ctrl.next_sample(after=k)
    assert ctrl.status.state == FAULT
    assert ctrl.status.faults >> FAULT_NAMES.index('overcurrent') & 1
    ctrl.command(k, 0.0, 1.0)                  # enable alone does not clear it
    k, *_, i_q = ctrl.next_sample(after=k)
    assert ctrl.status.state == FAULT and i_q == 0.0
    ctrl.command(k, 0.0, 0.0, enable=False)    # disable (k's answer): acknowledged
    k, *_ = ctrl.next_sample(after=k)
    assert ctrl.status.state == FAULT
    ctrl.command(k, 0.0, 1.0)                  # then enable: cleared
    k, *_ = ctrl.next_sample(after=k)
    assert ctrl.status.state == ENABLED and ctrl.status.faults == 0


def test_lockstep_watchdog_counts_simulated_time(rig):
    start, b, tmp = rig
    # silent periods go on after 0.5 s of wall time each; the first one is answered
    child, ctrl = start('mode:=lockstep', 'lockstep.resend_timeout:=0.5',
                        'lockstep.max_resends:=0', 'watchdog_timeout:=0.003')
    k = ctrl.next_sample(30.0)[0]
    while True:                                # answer until one lands within 0.5 s
        ctrl.command(k, 0.0, 5.0)
        last, k = k, ctrl.next_sample(after=k)[0]
        if ctrl.status.state == ENABLED:
            break
    while ctrl.status.state == ENABLED:        # silent: periods go on unanswered
        k = ctrl.next_sample()[0]
    assert ctrl.status.state == FAULT
    assert ctrl.status.faults >> FAULT_NAMES.index('command_timeout') & 1
    assert (k - last) % 256 == 4               # last command at t_last: 4 ms > 3 ms
    child.stop()


def test_load_set_through_the_parameter_service_and_disables_answering_in_lockstep(rig, ros):
    """motor_sim's ~/set_load is its parameter service: ``load_torque`` set live acts on
    the plant, a bad value is refused with the reason and changes nothing. The drive is
    answered with disable frames (what a bridge holding it sends): in lockstep each one
    answers its sample, so the clock keeps its pace with the gates off."""
    import math

    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    start, b, tmp = rig
    child, ctrl = start('mode:=lockstep')
    node = rclpy.create_node('motor_sim_rig_user')
    ticks = []
    node.create_subscription(Clock, '/clock', lambda m: ticks.append(
        m.clock.sec * 10**9 + m.clock.nanosec), QoSProfile(depth=1000,
                                                           reliability=ReliabilityPolicy.RELIABLE))
    try:
        client = AsyncParameterClient(node, 'motor_sim')
        deadline = time.monotonic() + 60
        while not client.services_are_ready():
            rclpy.spin_once(node, timeout_sec=0.1)
            assert time.monotonic() < deadline, 'motor_sim parameter services'

        def set_load(value):
            fut = client.set_parameters([Parameter('load_torque', value=value)])
            while not fut.done():
                rclpy.spin_once(node, timeout_sec=0.1)
            return fut.result().results[0]

        assert set_load(2.0).successful
        for bad in (math.nan, 5000.0):
            r = set_load(bad)
            assert not r.successful and 'load_torque' in r.reason, r.reason
        k = ctrl.next_sample(30.0)[0]
        for _ in range(50):                       # gates off, 2 N m: the rotor turns back
            ctrl.command(k, 0.0, 0.0, enable=False)
            k, omega, *_ = ctrl.next_sample(after=k)
        assert k == 50 and omega < -1.0, (k, omega)   # -T_L/J t = -37 rad/s at 50 ms
        # the simulated time: /clock at t = k Ts, in steps of one period, up to t_50
        deadline = time.monotonic() + 30
        while (not ticks or ticks[-1] < 50_000_000) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        assert ticks[-1] == 50_000_000, ticks[-5:]
        assert all(t % 1_000_000 == 0 for t in ticks) and ticks == sorted(ticks)
        child.stop()
        stats = json.loads((tmp / 'stats.json').read_text())
        # every disable was its sample's answer: no period ran unanswered
        assert stats['periods'] == 50 and stats['unanswered'] == 0
        assert stats['state'] == 'DISABLED'
    finally:
        node.destroy_node()


def test_a_real_drive_sends_what_it_measures_and_keeps_the_truth_on_its_topic(rig, ros):
    """drive.profile servo_2500: the feedback frames carry the drive's measurement
    (encoder angle, M/T speed, sensed currents), /motor_sim/true_state the plant's
    truth; both equal, sample by sample, the same Inverter and drive run in this
    process on the same commands (the feedback to its CAN resolution). A live drive
    value out of range, or one the drive cannot take, is refused with its reason; a
    read-only one is refused; a good one is taken."""
    import math

    import numpy as np
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from std_msgs.msg import Float64MultiArray

    from pmsm_control.config_files import package_config
    from pmsm_control.model.drive import named_profile
    from pmsm_control.model.inverter import Inverter, InverterSettings
    from pmsm_control.model.params import load_motor_file
    from pmsm_control.nodes.ros_msgs import OBSERVED_QOS
    from pmsm_control.nodes.true_state import TRUE_STATE_FIELDS, TRUE_STATE_TOPIC, unpack_rows

    start, b, tmp = rig
    node = rclpy.create_node('motor_sim_drive_rig')
    rows = []
    node.create_subscription(Float64MultiArray, TRUE_STATE_TOPIC,
                             lambda m: rows.extend(unpack_rows(m)), OBSERVED_QOS)
    try:
        servo = named_profile('servo_2500')
        motor, limits = load_motor_file(package_config('motor.yaml'))
        # compiled before motor_sim waits on this test's answers (its resend limit)
        Inverter(motor, limits, InverterSettings(), servo).warm_up()
        child, ctrl = start('mode:=lockstep', 'drive.profile:=servo_2500',
                            'true_state_batch:=10')
        deadline = time.monotonic() + 60
        while node.count_publishers(TRUE_STATE_TOPIC) < 1:
            rclpy.spin_once(node, timeout_sec=0.1)
            assert time.monotonic() < deadline, 'motor_sim publishing its true state'
        twin = Inverter(motor, limits, InverterSettings(), servo)
        # the voltage motor_sim decodes from the frame
        _, data = PROTO.encode_command(0, 0, 0.0, 3.0, True)
        u_q = PROTO.decode(PROTO.command_id, data).u_q
        fb, want = [], []
        k, omega, theta, i_d, i_q = ctrl.next_sample(30.0)
        time.sleep(0.5)                      # motor_sim matched this node's subscription
        for _ in range(120):
            rclpy.spin_once(node, timeout_sec=0.0)
            fb.append((omega, theta, i_d, i_q))
            s = twin.sample()
            want.append((s.omega, s.theta, s.i_d, s.i_q))
            ctrl.command(k, 0.0, 3.0)
            twin.command(0.0, u_q, True, at=0.0)
            twin.advance()
            k, omega, theta, i_d, i_q = ctrl.next_sample(after=k)
        fb, want = np.array(fb), np.array(want)
        # what the drive measures, to the frames' resolution (half a step, config/pmsm_drive.dbc)
        for col, lsb in enumerate((1e-4, PROTO.theta_lsb, 1e-3, 1e-3)):
            bad = np.nonzero(np.abs(fb[:, col] - want[:, col]) > 0.5 * lsb + 1e-9)[0]
            assert len(bad) == 0, (col, bad[:5], fb[bad[:3]], want[bad[:3]])
        deadline = time.monotonic() + 30
        while len(rows) < 100 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        f = {name: i for i, name in enumerate(TRUE_STATE_FIELDS)}
        true = np.array(rows[:100])
        assert list(true[:, f['k']]) == list(range(100))
        # the truth on its topic: the plant's state, not the measurement
        twin2 = Inverter(motor, limits, InverterSettings(), servo)
        truth = []
        for _ in range(100):
            s = twin2.true_sample()
            truth.append((s.omega, s.i_q))
            twin2.sample()
            twin2.command(0.0, u_q, True, at=0.0)
            twin2.advance()
        truth = np.array(truth)
        assert np.allclose(true[:, f['omega']], truth[:, 0], rtol=0, atol=1e-9)
        assert np.allclose(true[:, f['i_q']], truth[:, 1], rtol=0, atol=1e-9)
        # and they differ as a drive's do: the angle on the encoder's grid, noisy currents
        delta = 2 * math.pi / servo.position.counts
        assert np.all(np.abs(fb[:, 1] / delta - np.round(fb[:, 1] / delta)) * delta
                      <= 0.5 * PROTO.theta_lsb + 1e-9)
        err = fb[:100, 3] - true[:, f['i_q']]
        assert 0.005 < np.std(err) < 0.1, np.std(err)      # sigma 18 mA per phase, 12-bit ADC
        # live drive values: refused with the reason, or taken
        client = AsyncParameterClient(node, 'motor_sim')
        assert client.wait_for_services(30.0)

        def set_param(name, value):
            fut = client.set_parameters([Parameter(name, value=value)])
            while not fut.done():
                rclpy.spin_once(node, timeout_sec=0.1)
            return fut.result().results[0]
        r = set_param('drive.current.noise', -0.5)
        assert not r.successful and 'drive.current.noise' in r.reason, r.reason
        r = set_param('drive.inverter.dead_time', 6e-5)     # in range, but 60 % of a PWM period
        assert not r.successful and 'drive.inverter.dead_time' in r.reason \
            and 'half a PWM period' in r.reason, r.reason
        r = set_param('drive.position.lines', 1000)
        assert not r.successful and 'read-only' in r.reason, r.reason
        assert set_param('drive.current.noise', 0.0).successful
        ctrl.command(k, 0.0, 3.0)                 # the change acts from the next period
        ctrl.next_sample(after=k)
        child.stop()
        stats = json.loads((tmp / 'stats.json').read_text())
        assert stats['drive'] == 'servo_2500+inline' and stats['drive_seed'] == 1, stats
        assert stats['unanswered'] == 0, stats       # lockstep held: the twin's timing
    finally:
        node.destroy_node()


def test_hold_point_then_realtime_style_release(rig):
    start, b, tmp = rig
    child, ctrl = start('mode:=lockstep', 'lockstep.run_until:=0.0045')
    k = ctrl.next_sample(30.0)[0]
    for _ in range(4):
        ctrl.command(k, 0.0, 5.0)
        k = ctrl.next_sample(after=k)[0]
    ctrl.command(k, 0.0, 5.0)                  # k = 4 answered -> held before k = 5
    msg = None
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        m = ctrl.bus.recv(0.05)
        if m is not None and m.arbitration_id != PROTO.status_id:
            msg = m
    assert msg is None                         # nothing after the hold point
    child.stop()
    assert json.loads((tmp / 'stats.json').read_text())['k'] == 5


def test_realtime_clock_runs_without_commands(rig):
    start, b, tmp = rig
    child, ctrl = start('mode:=realtime')
    counters = [ctrl.next_sample(30.0)[0] for _ in range(50)]
    steps = {(b_ - a) % 256 for a, b_ in zip(counters, counters[1:])}
    assert 0 not in steps                      # a new sample each time (overruns skip some)
    assert ctrl.status.state == DISABLED
    child.stop()
    stats = json.loads((tmp / 'stats.json').read_text())
    assert stats['mode'] == 'realtime' and stats['periods'] >= 50 and 'missed' in stats


BAD = [
    ('mode:=fast', 'mode'),
    ('i_trip:=-1.0', 'i_trip'),
    ('pwm_period:=0.0003', 'pwm_period'),
    ('watchdog_timeout:=0.0001', 'watchdog_timeout'),
    ('plant.Phi_scale:=0.0', 'plant.Phi_scale'),
    ('lockstep.max_resends:=-1', 'lockstep.max_resends'),
    ('motor_file:=/nonexistent/motor.yaml', '/nonexistent/motor.yaml'),
    ('dbc_file:=/nonexistent/x.dbc', 'dbc_file'),
    ('i_trip:=abc', 'i_trip'),
    ('drive.profile:=servo_9999', 'drive.profile'),
    ('drive.current.noise:=-0.1', 'drive.current.noise'),
    ('drive.position.lines:=0', 'drive.position.lines'),
]


def test_bad_parameters_are_one_line_and_exit_2(tmp_path):
    """Every bad-input path, in parallel (they never reach the bus)."""
    env = child_env({'ROS_LOG_DIR': str(tmp_path / 'ros_log')})
    with Bringup(tmp_path, env) as b:
        children = [(b.start('motor_sim', '--ros-args', '-p', 'interface:=remote',
                             '-p', 'channel:=ws://127.0.0.1:9/', '-p', param,
                             log_name=f'motor_sim-{i}'), key)
                    for i, (param, key) in enumerate(BAD)]
        for child, key in children:
            assert child.popen.wait(120) == 2, (key, child.tail())
            lines = [ln for ln in child.tail(20).split(' | ') if ln.startswith('error:')]
            assert len(lines) == 1 and key in lines[0], (key, child.tail())
        child = b.start('motor_sim', '--ros-args', '-p', 'interface:=socketcan',
                        '-p', 'channel:=vcan9', log_name='motor_sim-socketcan')
        assert child.popen.wait(60) == 2
        assert 'vcan9' in child.tail() and 'ip link' in child.tail()


def test_every_angle_below_2pi_can_be_encoded():
    import math

    import numpy as np

    # The DBC's theta maximum covers raw 65535, so motor_sim sends any angle as is.
    lsb = PROTO.theta_lsb
    for th in np.concatenate([np.linspace(0.0, 3 * lsb, 50),
                              np.linspace(2 * math.pi - 4 * lsb, 2 * math.pi - 1e-15, 4000)]):
        _, data = PROTO.encode_motion(0, 1.0, float(th))
        got = PROTO.decode(PROTO.motion_id, data).theta
        err = min(abs(got - th), 2 * math.pi - abs(got - th))   # on the circle
        assert err <= 0.5 * lsb + 1e-12


def test_bus_server_restart_the_inverter_keeps_running_and_reconnects(tmp_path):
    """The bus goes away under a running inverter (the python-can-remote server
    stopped, then started again on its port): the clock keeps integrating, the node
    stays up, reopens the bus and sends feedback again."""
    from can_helpers import CanServer
    env = child_env({'ROS_LOG_DIR': str(tmp_path / 'ros_log')})
    server = CanServer().start()
    try:
        with Bringup(tmp_path / 'logs', env) as b:
            child = b.start('motor_sim', '--ros-args', '-p', 'interface:=remote',
                            '-p', f'channel:={server.url}', '-p', 'control_period:=0.002',
                            '-p', f'stats_file:={tmp_path / "stats.json"}')
            ctrl = Controller(server.url)
            first = ctrl.next_sample(60.0)[0]
            ctrl.close()
            server.stop()
            time.sleep(1.0)
            assert child.alive(), child.tail()
            server.start()
            ctrl = Controller(server.url)
            ctrl.next_sample(30.0)                 # feedback again on the new server
            ctrl.close()
            assert child.stop() == 0, child.tail()
    finally:
        server.stop()
    stats = json.loads((tmp_path / 'stats.json').read_text())
    assert stats['bus_failures'] >= 1 and stats['bus_reopens'] >= 1, stats
    assert stats['periods'] > 500 and stats['failure'] is None, (first, stats)  # >= 1 s at 2 ms

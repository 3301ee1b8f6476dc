"""The installed speed_controller in its own process, driven from this pytest process.

A test node here plays the drive: it publishes /drive/state, waits for the
/drive/command answering it, and steps the core's plant model (model/pmsm.py) by
control_period: a lockstep closed loop at 1 kHz-equivalent (no wall-clock timing).
Parameters are set through rclpy's AsyncParameterClient (the set_parameters
services), exactly what `ros2 param set` uses.
"""
from __future__ import annotations

import itertools
import math
import os
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from conftest import Proc
from pmsm_control.control.registry import CONTROLLERS
from pmsm_control.drive_interface import DriveState, status_word
from pmsm_control.model.pmsm import PMSM
from pmsm_control.nodes.observed import OBSERVED_FIELDS, unpack_observed
from pmsm_control.nodes.ros_msgs import (LOOP_QOS, OBSERVED_QOS, SETPOINT_QOS, StateValues,
                                         pack_state, unpack_command)

TS = 1e-3
ENABLED_WORD = float(status_word(DriveState.ENABLED, 0))
LOAD = 0.5   # N m, the paper's start load
#: seq continues across the tests: they all talk to the same node process
SEQ = itertools.count()
#: state_timeout at its maximum: the loop is lockstep, and a test process stalled on a
#: loaded machine must not look like a silent drive (only the stale-state test wants one)
DEFAULTS = dict(controller='bntsmc_ftdo', bntsmc__p1=7, bntsmc__q1=5, bntsmc__k2=1200.0, motor__Phi=0.32,
                state_timeout=10.0, delay_compensation=False)


@pytest.fixture(scope='module')
def controller(tmp_path_factory):
    """One speed_controller process for the module (start-up loads numba: seconds).

    Each test puts it into the state it needs through parameters and reads
    counters as differences, so the tests also run alone (-k).
    """
    tmp = tmp_path_factory.mktemp('speed_controller')
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
               ROS_LOG_DIR=str(tmp / 'ros_log'))
    proc = Proc('speed_controller', ['--ros-args', '-p', 'state_timeout:=10.0'], env, tmp)
    yield proc
    rc = proc.stop()
    out = proc.log_path.read_text(errors='replace')
    assert rc == 0 and 'Traceback' not in out, out


class Drive:
    """Test node: the drive side of the loop plus parameter client and diagnostics."""

    def __init__(self):
        self.node = rclpy.create_node('test_drive')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.state_pub = self.node.create_publisher(Float64MultiArray, '/drive/state', LOOP_QOS)
        self.ref_pub = self.node.create_publisher(Float64, '/speed_ref', SETPOINT_QOS)
        self.commands = []
        self.node.create_subscription(Float64MultiArray, '/drive/command',
                                      lambda m: self.commands.append(unpack_command(m)), LOOP_QOS)
        self.joints = []
        self.node.create_subscription(JointState, '/joint_states', self.joints.append, 1000)
        self.observed, self.d1 = [], []
        self.node.create_subscription(Float64MultiArray, '/speed_controller/observed',
                                      lambda m: self.observed.extend(unpack_observed(m)),
                                      OBSERVED_QOS)
        self.node.create_subscription(Float64, '/d1_hat', lambda m: self.d1.append(m.data),
                                      OBSERVED_QOS)
        self.diag = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.params = AsyncParameterClient(self.node, 'speed_controller')
        self.plant = PMSM()
        self.plant.step(0.0, 0.0, 0.0, TS)     # load the compiled kernel now, not mid-loop
        self.plant.reset()
        self.seq = next(SEQ)

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == 'speed_controller: control loop':
                self.diag = {kv.key: kv.value for kv in st.values}

    def spin_until(self, pred, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return
            self.executor.spin_once(timeout_sec=0.01)
        pytest.fail(f'timed out after {timeout:g} s waiting for {what}')

    def connect(self, timeout=90.0):
        """Wait for the node: parameter services up, loop topics matched."""
        self.spin_until(lambda: self.params.services_are_ready(), timeout, 'parameter services')
        self.spin_until(lambda: self.state_pub.get_subscription_count() > 0
                        and self.node.count_publishers('/drive/command') > 0
                        and self.ref_pub.get_subscription_count() > 0, timeout, 'loop topics')

    def set_ref(self, r):
        self.ref_pub.publish(Float64(data=float(r)))

    def publish_state(self, seq=None):
        seq = self.seq if seq is None else seq
        p = self.plant
        self.state_pub.publish(pack_state(StateValues(
            seq, seq * TS, p.omega, p.theta, p.i_d, p.i_q, 311.0, ENABLED_WORD)))

    def exchange(self, timeout=30.0):
        """One lockstep sample: state out, wait for its command, step the plant by Ts."""
        seq = self.seq
        self.publish_state()
        n = len(self.commands)
        self.spin_until(lambda: any(c.seq == seq for c in self.commands[n - 1:]), timeout,
                        f'the command answering seq {seq}')
        cmd = next(c for c in self.commands[n - 1:] if c.seq == seq)
        self.plant.step(cmd.u_d, cmd.u_q, LOAD, TS)
        self.seq = next(SEQ)
        return cmd

    def run(self, n):
        return [self.exchange() for _ in range(n)]

    def call(self, future, timeout=30.0):
        self.spin_until(future.done, timeout, 'a parameter service reply')
        return future.result()

    def set(self, **values):
        """set_parameters (one at a time, like `ros2 param set`); results in order."""
        params = [Parameter(k.replace('__', '.'), value=v) for k, v in values.items()]
        return self.call(self.params.set_parameters(params)).results

    def get(self, name):
        return Parameter.from_parameter_msg(
            _named(name, self.call(self.params.get_parameters([name])).values[0])).value

    def wait_diag(self, pred, what, timeout=30.0):
        self.diag = {}
        self.spin_until(lambda: self.diag and pred(self.diag), timeout, what)
        return self.diag

    def counters(self, diag=None):
        """Integer counters of ``diag`` (default: the next diagnostics message)."""
        d = diag or self.wait_diag(lambda d: True, 'diagnostics')
        return {k: int(v) for k, v in d.items() if v.lstrip('-').isdigit()}

    def fresh_start(self, **params):
        """Defaults plus ``params``; wait until the node awaits a new drive (restart)."""
        self.connect()
        assert all(r.successful for r in self.set(state_timeout=0.05)), 'state_timeout'
        self.wait_diag(lambda d: d['state'] in ('stale', 'waiting'), 'the node to wait')
        # at once: one at a time, p1 could be refused against the q1 a test left behind
        values = [Parameter(k.replace('__', '.'), value=v) for k, v in {**DEFAULTS, **params}.items()]
        result = self.call(self.params.set_parameters_atomically(values)).result
        assert result.successful, result.reason
        return self.counters()

    def close(self):
        self.node.destroy_node()


def _named(name, value_msg):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    return ParameterMsg(name=name, value=value_msg)


@pytest.fixture
def drive(ros):
    d = Drive()
    yield d
    d.close()


def delta(after, before):
    return {k: after[k] - before.get(k, 0) for k in after}


def test_duplicate_reordered_missing_and_nan_samples(controller, drive):
    before = drive.fresh_start()
    first = drive.seq
    drive.run(10)                                  # first .. first+9 answered
    last = drive.seq - 1
    # A duplicate and a reordered sample, each counted before the next goes out (the
    # node's subscription keeps the newest sample only: sent back to back, one could
    # overwrite the other), then a gap of 2.
    for seq, key in ((last, 'dropped_duplicate'), (last - 4, 'dropped_reordered')):
        n = drive.counters()[key]
        drive.publish_state(seq)
        drive.wait_diag(lambda d: int(d[key]) == n + 1, f'{key} counted')
    drive.publish_state(last + 3)
    drive.spin_until(lambda: drive.commands[-1].seq == last + 3, 30.0, 'the answer to the gap')
    assert [c.seq for c in drive.commands] == list(range(first, last + 1)) + [last + 3], \
        drive.commands[:3]
    # A sample with a non-finite measurement: answered with enable=0, never fed to the law.
    drive.plant.x[2] = math.nan
    drive.publish_state(last + 4)
    drive.spin_until(lambda: drive.commands[-1].seq == last + 4, 30.0, 'the answer to NaN')
    assert drive.commands[-1][2:] == (0.0, 0.0, 0.0)
    d = delta(drive.counters(), before)
    assert (d['samples'], d['dropped_duplicate'], d['dropped_reordered'], d['seq_gaps']) == \
        (12, 1, 1, 2)
    assert d['bad_measurement'] == 1
    for _ in range(4):                             # keep SEQ ahead of what was sent
        next(SEQ)


def test_tracks_the_setpoint_in_lockstep_and_ignores_bad_setpoints(controller, drive):
    before = drive.fresh_start()
    drive.set_ref(50.0)
    # The setpoint and the first sample travel on different topics: wait until the
    # node has taken the setpoint (its diagnostics say so) before closing the loop.
    drive.wait_diag(lambda d: d['setpoint'] == '50', 'setpoint taken')
    drive.run(250)                               # 0.25 s of drive time
    drive.set_ref(float('nan'))                  # must be ignored...
    drive.set_ref(float('inf'))                  # ...and so must this
    drive.set_ref(1.0e6)                         # clamped to speed_limit
    drive.set_ref(60.0)
    drive.wait_diag(lambda d: d['setpoint'] == '60', 'the last setpoint')
    cmds = drive.run(250)
    assert abs(drive.plant.omega - 60.0) < 0.5, drive.plant.omega
    assert all(math.isfinite(c.u_d) and math.isfinite(c.u_q) and c.enable == 1.0 for c in cmds)
    diag = drive.diag
    d = delta(drive.counters(), before)
    assert d['samples'] == 500 and d['setpoints_rejected'] == 2 and d['setpoints_clamped'] == 1
    assert d['seq_gaps'] == 0 and d['stale_faults'] == 0
    assert diag['state'] == 'running' and diag['active_controller'] == 'bntsmc_ftdo'
    assert float(diag['loop_time_total_p50_us']) > 0
    out = controller.output()
    assert 'rejected (not finite)' in out and 'clamped' in out


def test_joint_states_name_the_rotor_unwrapped_angle_speed_and_torque(controller, drive):
    """/joint_states, one per answered sample: the drive's theta in [0, 2 pi) unwrapped
    (its steps add up to the integral of the speed, over several turns), omega, and
    the torque of eq. (3) from the sample's currents and the node's motor model."""
    drive.fresh_start()
    drive.set_ref(60.0)
    drive.wait_diag(lambda d: d['setpoint'] == '60', 'setpoint taken')
    drive.executor.spin_once(timeout_sec=0.1)
    n0, sent = len(drive.joints), []
    for _ in range(300):                          # 0.3 s: up to 60 rad/s, 2 turns and more
        p = drive.plant
        sent.append((drive.seq, p.theta, p.omega, p.i_d, p.i_q))
        drive.exchange()
    drive.spin_until(lambda: len(drive.joints) >= n0 + 300, 10.0, 'a joint state per sample')
    joints = drive.joints[-300:]
    assert [list(j.name) for j in joints] == [['motor']] * 300
    assert [j.velocity[0] for j in joints] == [s[2] for s in sent]
    phi, n_p = DEFAULTS['motor__Phi'], 4                      # L_d = L_q: no reluctance term
    assert all(math.isclose(j.effort[0], n_p * phi * s[4], rel_tol=1e-12, abs_tol=1e-12)
               for j, s in zip(joints, sent))
    pos = np.array([j.position[0] for j in joints])
    theta = np.array([s[1] for s in sent])
    assert theta.max() < 2 * math.pi and pos[-1] - pos[0] > 2 * math.pi   # wrapped; unwrapped
    turns = (pos - theta) / (2 * math.pi)                   # the drive's angle, whole turns on
    assert np.allclose(turns, np.round(turns), atol=1e-9), turns
    omega = np.array([s[2] for s in sent])
    integral = np.sum(0.5 * (omega[1:] + omega[:-1]) * TS)
    assert abs((pos[-1] - pos[0]) - integral) < 0.01, (pos[-1] - pos[0], integral)
    assert all(j.header.stamp.sec > 0 for j in joints)       # the node's (system) clock
    # the joint's name is a live parameter (a namespaced axis names its joint)
    assert drive.set(joint_name='axis0')[0].successful
    drive.exchange()
    drive.spin_until(lambda: list(drive.joints[-1].name) == ['axis0'], 10.0, 'the new name')
    assert not drive.set(joint_name=' ')[0].successful       # no name: refused, with reason
    assert drive.set(joint_name='motor')[0].successful


def test_stale_state_gives_zero_command_enable_0_and_recovers(controller, drive):
    before = drive.fresh_start()
    drive.set_ref(40.0)
    drive.wait_diag(lambda d: d['setpoint'] == '40', 'setpoint taken')
    last = drive.run(250)[-1]
    # The drive goes silent: within state_timeout (+ one check) a disable command. The
    # short timeout only from here, so that a stall of this process mid-run is no fault.
    n = len(drive.commands)
    assert drive.set(state_timeout=0.3)[0].successful
    drive.spin_until(lambda: len(drive.commands) > n, 30.0, 'the stale-state command')
    stale = drive.commands[-1]
    assert (stale.u_d, stale.u_q, stale.enable) == (0.0, 0.0, 0.0)
    assert stale.seq == last.seq                 # it answers no new sample
    drive.wait_diag(lambda d: d['state'] == 'stale', 'the stale fault')
    assert drive.set(state_timeout=10.0)[0].successful    # no second fault from here
    # State returns (the plant was held): the law restarts from the measured state.
    after = drive.run(250)
    assert all(c.enable == 1.0 for c in after)
    kick = max(abs(after[0].u_q - last.u_q), abs(after[0].u_d - last.u_d))
    assert kick < 10.0, kick                     # no kick (u_max is 180 V)
    assert abs(drive.plant.omega - 40.0) < 0.5
    diag = drive.wait_diag(lambda d: d['state'] == 'running', 'recovery')
    assert delta(drive.counters(diag), before)['stale_faults'] == 1


def test_delay_compensation_switches_live(controller, drive):
    """The predictor goes on, to auto and off through the bumpless path; auto, true and
    false are taken as strings and as the former bools, anything else is refused."""
    drive.fresh_start()
    assert drive.get('delay_compensation') is False
    for bad in (1, 'maybe'):
        (res,) = drive.set(delay_compensation=bad)
        assert not res.successful and 'auto, true or false' in res.reason, res.reason
    assert drive.set(delay_compensation='auto')[0].successful
    drive.run(2)
    assert drive.wait_diag(lambda d: d['pending_change'] == 'False',
                           'auto applied')['delay_compensation'] == 'auto'
    assert drive.set(delay_compensation=True)[0].successful
    drive.run(2)
    diag = drive.wait_diag(lambda d: d['pending_change'] == 'False', 'the change applied')
    assert diag['delay_compensation'] == 'True'
    drive.run(50)             # the lockstep drive has no delay: stay short, then back off
    assert all(math.isfinite(c.u_q) for c in drive.commands[-50:])
    drive.set(**DEFAULTS)
    drive.run(2)
    assert drive.wait_diag(lambda d: d['pending_change'] == 'False',
                           'back off')['delay_compensation'] == 'False'


def test_parameters_set_and_rejected_with_reasons(controller, drive):
    before = drive.fresh_start()

    def rejected(**kv):
        (res,) = drive.set(**kv)
        assert not res.successful, kv
        return res.reason

    # Caught by the descriptors (rclpy), before the node's own check:
    assert 'bntsmc.p1' in rejected(bntsmc__p1=8) and 'step' in rejected(bntsmc__p1=8)
    assert 'bntsmc.k2' in rejected(bntsmc__k2=-5.0)
    reason = rejected(control_period=2e-3)
    assert 'read-only' in reason and 'control_period' in reason
    reason = rejected(motor__n_p=5)
    assert 'read-only' in reason and 'motor.n_p' in reason
    assert 'motor.R_s' in rejected(motor__R_s=-0.5)
    # Caught by building the new law off-line (the node's callback):
    reason = rejected(bntsmc__p1=11)                    # 11/5 > 2
    assert 'bntsmc.p1' in reason and 'p/q' in reason
    assert 'ftdo.lambda1' in rejected(ftdo__lambda1=0.0)
    reason = rejected(limits__V_dc=150.0)               # back-EMF at speed_limit > V_dc/sqrt(3)
    assert 'speed_limit' in reason and 'V_dc' in reason
    assert 'controller' in rejected(controller='nope')
    assert drive.get('bntsmc.p1') == 7 and drive.get('bntsmc.k2') == 1200.0
    # Accepted: a gain, a consistent pair atomically (11/7 in (1, 2)), a controller switch.
    assert drive.set(bntsmc__k2=1500.0)[0].successful
    assert drive.set(motor__Phi=0.33)[0].successful     # the nominal model is live too
    res = drive.call(drive.params.set_parameters_atomically(
        [Parameter('bntsmc.p1', value=11), Parameter('bntsmc.q1', value=7)]))
    assert res.result.successful, res.result.reason
    assert drive.get('bntsmc.k2') == 1500.0 and drive.get('bntsmc.p1') == 11
    assert drive.set(controller='pi')[0].successful
    diag = drive.wait_diag(lambda d: d['pending_change'] == 'True', 'the queued change')
    assert diag['active_controller'] == 'bntsmc_ftdo'  # applied at the next sample...
    drive.run(2)
    diag = drive.wait_diag(lambda d: d['pending_change'] == 'False', 'the change applied')
    assert diag['active_controller'] == 'pi'           # ...which has come
    d = delta(drive.counters(), before)
    assert d['param_changes_rejected'] == 4      # the descriptor rejections never reach the node
    assert d['param_changes_applied'] == 4
    drive.set(**DEFAULTS)


def test_rejected_change_leaves_the_running_law_untouched(ros):
    """In-process node (own context and domain, not spun): the callback path itself."""
    from pmsm_control.nodes.speed_controller import SpeedController

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']) % 100 + 1)
    node = SpeedController(warm_up=False, context=ctx)
    try:
        state = StateValues(0, 0.0, 10.0, 0.0, 0.1, 1.0, 311.0, ENABLED_WORD)
        for seq in range(5):
            node._on_state(pack_state(state._replace(seq=seq)))
        law, ctrl = node.law, node.law.controller
        x = ctrl.x.copy()
        for bad in (Parameter('bntsmc.p1', value=11), Parameter('limits.V_dc', value=150.0),
                    Parameter('controller', value='lqr')):
            assert not node.set_parameters([bad])[0].successful
            assert node.law is law and law.controller is ctrl and not law.pending
            assert (ctrl.x == x).all()
        assert node.get_parameter('bntsmc.p1').value == 7
        # rclpy's own parameter is not ours to veto
        assert node.set_parameters([Parameter('use_sim_time', value=False)])[0].successful
        assert node.set_parameters([Parameter('bntsmc.c1', value=400.0)])[0].successful
        assert law.pending and law.controller is ctrl        # not before the next sample
        node._on_state(pack_state(state._replace(seq=5)))
        assert law.controller is not ctrl and law.controller.gains['bntsmc'].c1 == 400.0
        node._on_state(pack_state(state._replace(seq=math.nan)))      # dropped, counted
        node._on_state(pack_state(state._replace(seq=6)))             # still in sequence
        assert node.count['bad_layout'] == 1 and node.count['samples'] == 7
        assert node.count['seq_gaps'] == 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('override, key', [
    ('bntsmc.p1:=11', 'bntsmc.p1'),        # built off-line: 11/5 outside (1, 2)
    ('bntsmc.p1:=8', 'bntsmc.p1'),         # descriptor: even exponent
    ('bntsmc.c1:=500', 'bntsmc.c1'),       # integer for a double parameter
    ('controller:=lqr', 'controller'),
])
def test_bad_start_parameter_is_one_line_and_exit_2(spawn, override, key):
    proc = spawn('speed_controller', '--ros-args', '-p', override)
    assert proc.popen.wait(120) == 2
    out = proc.output()
    assert 'error:' in out and key in out and 'Traceback' not in out, out


def test_sigusr1_writes_every_threads_stack_and_the_node_goes_on(controller, drive):
    """``kill -USR1``: the stacks of all its threads in its log (what the soak takes
    from a process that stops answering, nodes/stacks.py); it answers afterwards."""
    import signal
    drive.connect()                 # up: the handler is in place before the node exists
    before = controller.log_path.read_text(errors='replace')
    os.kill(controller.popen.pid, signal.SIGUSR1)
    deadline = time.monotonic() + 10.0
    while True:
        out = controller.log_path.read_text(errors='replace')[len(before):]
        if out.count('(most recent call first)') >= 2 or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    # the main thread spinning, the stale-state watchdog waiting: two threads at least
    assert out.count('(most recent call first)') >= 2, out
    assert 'speed_controller.py' in out and '_watch_state' in out, out
    assert controller.popen.poll() is None
    # still a working node: it answers a parameter read
    assert drive.get('controller') in CONTROLLERS


def test_observed_batches_carry_every_answered_sample_with_its_seq(controller, drive):
    """~/observed: observed_batch rows per message, one per answered sample, the same
    values as the per-sample topics and the commands; a live change of the batch size
    sends the partial batch first; 0 publishes none."""
    drive.fresh_start(observed_batch=7)
    drive.set_ref(30.0)
    drive.wait_diag(lambda d: d['setpoint'] == '30', 'setpoint taken')
    drive.observed.clear(), drive.d1.clear()
    first = drive.seq
    cmds = drive.run(40)                 # 5 full batches of 7 and 5 rows pending
    drive.spin_until(lambda: len(drive.observed) >= 35 and len(drive.d1) >= 40, 30,
                     '35 observed rows')
    assert len(drive.observed) == 35     # the last 5 wait for their batch
    assert all(r.successful for r in drive.set(observed_batch=0))
    drive.spin_until(lambda: len(drive.observed) >= 40, 30, 'the partial batch')
    rows = np.array(drive.observed)
    col = {f: i for i, f in enumerate(OBSERVED_FIELDS)}
    assert rows[:, col['seq']].tolist() == list(range(first, first + 40))
    assert rows[:, col['u_q']].tolist() == [c.u_q for c in cmds]
    assert rows[:, col['u_d']].tolist() == [c.u_d for c in cmds]
    assert rows[:, col['d1_hat']].tolist() == drive.d1[-40:]
    assert np.all(np.diff(rows[:, col['stamp']]) >= 0)
    assert 0 < rows[-1, col['reference']] <= 30.0        # shaped towards the setpoint
    drive.run(20)                                          # batch 0: nothing published
    drive.spin_until(lambda: len(drive.d1) >= 60, 30, 'the per-sample topics')
    assert len(drive.observed) == 40
    assert all(r.successful for r in drive.set(observed_batch=50))
    assert not drive.set(observed_batch=-1)[0].successful

"""drive_bridge as the installed executable in its own process, on a python-can-remote bus.

The test process plays the inverter (can_helpers.Inverter on a remote python-can
bus) and the controller side (an rclpy node: /drive/state in, /drive/command out,
/diagnostics in). Deadlines are generous functional limits, not timing claims: every
check waits for the condition it asserts (a frame, a diagnostics value, a drop reason
naming the command's seq), never for a stretch of time.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import import_required  # noqa: E402

rclpy = import_required('rclpy')          # make test: must be there (conftest.missing)

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from can_helpers import CanServer, Inverter  # noqa: E402
from conftest import REPO, wait_for  # noqa: E402
from pmsm_control.drive_can.protocol import DriveProtocol  # noqa: E402
from pmsm_control.drive_interface import DriveState, Fault, status_word  # noqa: E402
from pmsm_control.drive_interface import COMMAND_TOPIC, STATE_TOPIC  # noqa: E402
from pmsm_control.nodes.ros_msgs import (DIAGNOSTICS_QOS, LOOP_QOS, CommandValues,  # noqa: E402
                                         pack_command, unpack_state)

proto = DriveProtocol()
DEADLINE = 20.0       # s, functional deadline for anything to happen (loaded CI machines)


class Controller:
    """The ROS side in the test process: states, diagnostics, optional echo commands."""

    def __init__(self):
        if not rclpy.ok():
            rclpy.init()
        self.node = rclpy.create_node('drive_bridge_test')
        self.states = []
        self.diags = []
        self.respond = False
        self.cmd_pub = self.node.create_publisher(Float64MultiArray, COMMAND_TOPIC, LOOP_QOS)
        self.node.create_subscription(Float64MultiArray, STATE_TOPIC, self._on_state, LOOP_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      lambda m: self.diags.append(m.status[0]), DIAGNOSTICS_QOS)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_state(self, msg):
        st = unpack_state(msg)
        self.states.append(st)
        if self.respond:
            # u_d carries the inverter's sample counter (omega encodes k, see
            # Inverter.sample_values), so a test can check the frame's ``answers``.
            k = round((st.omega - 10.0) / 0.001)
            self.command(st.seq, u_d=0.01 * (k % 256), u_q=-2.5)

    def call(self, service: str) -> Trigger.Response:
        """A std_srvs/Trigger service of a bridge (e.g. '/drive_bridge/enable')."""
        client = self.node.create_client(Trigger, service)
        try:
            assert client.wait_for_service(DEADLINE), f'{service} not offered'
            fut = client.call_async(Trigger.Request())
            wait_for(fut.done, DEADLINE, what=f'the answer of {service}')
            return fut.result()
        finally:
            self.node.destroy_client(client)

    def unanswered_seq(self) -> int:
        """Stop answering; the seq of a state the bridge published that no command
        answers. (A state appended after ``respond`` went off is not answered: the
        callback appends before it looks at the flag.)"""
        self.respond = False
        n = len(self.states)
        wait_for(lambda: len(self.states) > n, DEADLINE, what='a state left unanswered')
        return int(self.states[-1].seq)

    def command(self, seq, u_d=1.0, u_q=2.0, enable=1.0):
        self.cmd_pub.publish(pack_command(CommandValues(float(seq), 0.0, u_d, u_q, enable)))

    def diag(self, text: str):
        """The latest bridge diagnostics whose message contains text, or None."""
        for s in reversed(list(self.diags)):
            if s.name.startswith('drive_bridge') and text in s.message:
                return s
        return None

    def now(self) -> str:
        """The message of the bridge's latest diagnostics ('' before any)."""
        for s in reversed(list(self.diags)):
            if s.name.startswith('drive_bridge'):
                return s.message
        return ''

    def value(self, key: str) -> str | None:
        for s in reversed(list(self.diags)):
            if s.name.startswith('drive_bridge'):
                return {kv.key: kv.value for kv in s.values}.get(key)
        return None

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def server():
    srv = CanServer().start()
    yield srv
    srv.stop()


@pytest.fixture
def inverter(server):
    inv = Inverter(server.url, proto)
    yield inv
    inv.close()


@pytest.fixture
def controller():
    c = Controller()
    yield c
    c.close()


def start_bridge(spawn, server, *extra):
    return spawn('drive_bridge', '--ros-args', '-p', 'interface:=remote',
                 '-p', f'channel:={server.url}', '-p', 'diagnostics_period:=0.2', *extra)


def wait_bridge_up(bridge, controller, inverter):
    """Feed the bridge until its /drive/state reaches the controller."""
    inverter.feeding.set()
    try:
        wait_for(lambda: controller.states, DEADLINE, what='first /drive/state')
    except BaseException:
        print(bridge.output())
        raise


def enabled_commands(inverter, t0=0.0):
    return [c for c in inverter.commands_since(t0) if c.enable]


def dropped(controller, seq, reason):
    """Wait until the bridge reports the command for ``seq`` dropped for ``reason``: it
    was taken and not forwarded (a command is either forwarded or dropped, once)."""
    want = f'seq {seq}: {reason}'
    try:
        wait_for(lambda: controller.value('last_command_drop') == want, DEADLINE,
                 what=f'{want!r} in last_command_drop')
    except BaseException:
        print('last_command_drop at the end:', controller.value('last_command_drop'))
        raise


def frames_sent_in_all(bridge) -> int:
    """The bridge's exit line: how many CAN frames it sent since it was configured."""
    found = re.search(r'(\d+) CAN frames sent in all', bridge.output())
    assert found, f'no exit line from the bridge\n{bridge.output()[-2000:]}'
    return int(found.group(1))


def test_feedback_to_state_and_command_to_frame(spawn, server, inverter, controller):
    # a command timeout would disable the drive (the test inverter reports it): not
    # what this test is about, and a loaded machine gives one now and then at 10 ms
    bridge = start_bridge(spawn, server, '-p', 'command_timeout:=0.5')
    wait_bridge_up(bridge, controller, inverter)
    controller.respond = True
    # Run past two wraps of the 8-bit counter.
    wait_for(lambda: len(controller.states) > 600, 60, what='600 states')
    states = list(controller.states)
    seqs = [s.seq for s in states]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert seqs[-1] - seqs[0] > 512              # unwrapped: no reset at 255
    # Consistent snapshot: every field of one state comes from the same sample k
    # (omega encodes k; theta and i_q must belong to that k).
    for st in states[-100:]:
        k = round((st.omega - 10.0) / 0.001)
        _, theta, i_d, i_q = inverter.sample_values(k)
        assert st.theta == pytest.approx(theta, abs=proto.theta_lsb)
        assert st.i_q == pytest.approx(i_q, abs=0.0005) and st.i_d == pytest.approx(i_d)
        assert st.u_dc == pytest.approx(311.0) and st.status == status_word(1, 0)
    assert all(b.stamp >= a.stamp for a, b in zip(states, states[1:]))
    # Commands: one frame per answered state, voltages within an LSB, answers = seq mod 256.
    wait_for(lambda: len(enabled_commands(inverter)) > 100, DEADLINE, what='command frames')
    cmds = enabled_commands(inverter)
    for c in cmds[-50:]:
        assert c.u_q == pytest.approx(-2.5, abs=0.005)
        assert c.answers == round(c.u_d / 0.01)     # the inverter's counter of the sample
    counters = [c.counter for _, c in inverter.commands]
    assert all((b - a) % 256 == 1 for a, b in zip(counters, counters[1:]))  # rolling counter


def test_command_watchdog_disables_then_commands_resume(spawn, server, inverter, controller):
    bridge = start_bridge(spawn, server, '-p', 'command_timeout:=0.02')
    wait_bridge_up(bridge, controller, inverter)
    controller.respond = True
    wait_for(lambda: len(enabled_commands(inverter)) > 20, DEADLINE, what='enabled commands')
    controller.respond = False
    t_stop = time.monotonic()
    wait_for(lambda: any(not c.enable for c in inverter.commands_since(t_stop)), DEADLINE,
             what='disable frame after the command timeout')
    wait_for(lambda: controller.diag('command timeout'), DEADLINE, what='WARN diagnostics')
    assert controller.diag('command timeout').level == b'\x01'
    # The bridge keeps the drive disabled (repeated disable frames) while nothing comes.
    wait_for(lambda: sum(not c.enable for c in inverter.commands_since(t_stop)) >= 3,
             DEADLINE, what='repeated disable frames')
    controller.respond = True
    t_resume = time.monotonic()
    wait_for(lambda: enabled_commands(inverter, t_resume), DEADLINE, what='resumed commands')
    wait_for(lambda: controller.diag('running'), DEADLINE, what='OK diagnostics again')


def test_feedback_watchdog_reports_a_fault_and_holds_the_drive(
        spawn, server, inverter, controller):
    bridge = start_bridge(spawn, server, '-p', 'feedback_timeout:=0.05')
    wait_bridge_up(bridge, controller, inverter)
    controller.respond = True
    wait_for(lambda: enabled_commands(inverter), DEADLINE, what='enabled commands')
    late = controller.unanswered_seq()
    k = inverter.pause()
    t0 = time.monotonic()
    # Every sample sent has reached the bridge before the fault counts: the bus server
    # relays frames through a websocket, and a stall of it under load can time the
    # feedback out early and then deliver the rest, which ends that timeout again.
    wait_for(lambda: inverter.k_of(controller.states[-1].omega) == k - 1, DEADLINE,
             what='the last sample sent as /drive/state')
    n = len(controller.diags)

    def fault():
        fresh = [d for d in controller.diags[n:] if d.name.startswith('drive_bridge')]
        return fresh and 'feedback timeout' in fresh[-1].message and fresh[-1]
    wait_for(fault, DEADLINE, what='feedback fault after the last sample')
    assert fault().level == b'\x02'
    wait_for(lambda: any(not c.enable for c in inverter.commands_since(t0)), DEADLINE,
             what='disable frame after the feedback timeout')
    # A late command for a published, unanswered sample (valid but for the missing
    # feedback) is taken and dropped, not forwarded, while the feedback is gone.
    t1 = time.monotonic()
    controller.command(late)
    dropped(controller, late, 'no feedback from the drive')
    assert not [c for c in enabled_commands(inverter, t1) if c.answers == late % 256]
    inverter.feeding.set()
    wait_for(lambda: controller.diag('running'), DEADLINE, what='recovery after feedback')
    assert int(controller.value('feedback_timeouts')) >= 1


def test_malformed_frames_are_counted_and_dropped(spawn, server, inverter, controller):
    bridge = start_bridge(spawn, server, '-p', 'feedback_timeout:=5.0')
    wait_bridge_up(bridge, controller, inverter)
    k = inverter.pause()                         # the last sample sent is k - 1 ...
    wait_for(lambda: inverter.k_of(controller.states[-1].omega) == k - 1, DEADLINE,
             what='the last sample sent as /drive/state')   # ... and nothing follows it
    n0, seq0 = len(controller.states), controller.states[-1].seq

    def sample(j):
        for frame in proto.encode_sample(j % 256, *inverter.sample_values(j)):
            inverter.send(frame)

    _, good = proto.encode_motion(k % 256, 1.0, 1.0)
    sample(k)                                    # good
    # /drive/state is keep-last 1: wait for each good sample before the next one.
    wait_for(lambda: controller.states[-1].seq == seq0 + 1, DEADLINE, what='good sample k')
    inverter.send_raw(0x7FF, bytes(8))           # unknown ID
    inverter.send_raw(0x120, good, is_extended_id=True)   # extended ID: unknown
    inverter.send_raw(0x120, good[:-1])          # wrong DLC
    inverter.send_raw(0x121, bytes(8))           # wrong DLC
    sample(k)                                    # same counter: a resend, same seq
    sample(k - 5)                                # stale counter
    wait_for(lambda: controller.value('stale_counter') == '1', DEADLINE,
             what='counters on /diagnostics')
    assert controller.value('unknown_id') == '2'
    assert controller.value('bad_length') == '2'
    assert controller.value('resent_samples') == '1'
    assert controller.value('duplicate_counter') == '0'
    sample(k + 1)                                # good
    wait_for(lambda: controller.states[-1].seq == seq0 + 2, DEADLINE, what='good sample k+1')
    # None from junk; the resend (if keep-last 1 delivered it) carries seq0 + 1 again.
    seqs = [s.seq for s in controller.states[n0:]]
    assert set(seqs) == {seq0 + 1, seq0 + 2} and seqs == sorted(seqs), seqs
    assert bridge.popen.poll() is None


def test_bus_server_stopped_and_restarted_is_reported_and_recovered(
        spawn, server, inverter, controller):
    bridge = start_bridge(spawn, server, '-p', 'reconnect_backoff_max:=0.5')
    wait_bridge_up(bridge, controller, inverter)
    inverter.feeding.clear()
    server.stop()
    wait_for(lambda: controller.diag('CAN bus down'), DEADLINE, what='bus down diagnostics')
    assert controller.diag('CAN bus down').level == b'\x02'
    # the bridge tries to reopen and fails while the server is down (the reason changes
    # from the receive error to the failed open)
    wait_for(lambda: controller.diag('CAN bus down: cannot open CAN bus'), DEADLINE,
             what='a failed reopen attempt')
    server.start()
    inverter.reconnect()
    wait_for(lambda: controller.value('bus_reopens') not in (None, '0'), DEADLINE,
             what=f'bus reopened\n{bridge.output()}')
    n = len(controller.states)
    inverter.feeding.set()
    wait_for(lambda: len(controller.states) > n + 10, DEADLINE, what='states after recovery')
    assert int(controller.value('bus_failures')) >= 1
    assert bridge.popen.poll() is None


@pytest.mark.parametrize('controller_process', ['speed_controller', 'echo_controller'])
def test_killed_controller_process_gets_the_drive_disabled(
        spawn, server, inverter, controller, ros_env, controller_process):
    """kill -9 of the process that sends /drive/command: the watchdog disables.

    speed_controller is the package's node (H4); echo_controller.py a minimal
    responder, so that the bridge's part is tested whatever the law does.
    """
    bridge = start_bridge(spawn, server, '-p', 'command_timeout:=0.02')
    wait_bridge_up(bridge, controller, inverter)
    if controller_process == 'speed_controller':
        # Interpreted kernels: a cold numba cache (any source edit) would otherwise
        # compile for a minute on a busy machine before the first command.
        env = dict(ros_env, PMSM_NO_JIT='1')
        responder = spawn('speed_controller', '--ros-args', '-p', 'state_timeout:=1.0',
                          env=env).popen
    else:
        script = Path(__file__).with_name('echo_controller.py')
        responder = subprocess.Popen([sys.executable, str(script)], env=ros_env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                                     start_new_session=True)
    try:
        try:
            wait_for(lambda: len(enabled_commands(inverter)) > 20, 60,
                     what='commands from the controller process')
        except BaseException:
            print([d for d in controller.diags if not d.name.startswith('drive_bridge')][-1:])
            print(controller.diags[-1:])
            raise
        os.killpg(responder.pid, signal.SIGKILL)           # kill -9
        responder.wait(10)
        t_kill = time.monotonic()
        wait_for(lambda: any(not c.enable for c in inverter.commands_since(t_kill)),
                 DEADLINE, what='disable frame after kill -9')
        # The functional claim: disabled, and it stays disabled: the watchdog goes on
        # sending disable frames, ten in a row with nothing enabled between them. (A
        # command already in flight when the process died may still be forwarded right
        # after the kill; it is followed by the watchdog's disables all the same.)
        def trailing_disables():
            after = inverter.commands_since(t_kill)
            run = 0
            for c in reversed(after):
                if c.enable:
                    break
                run += 1
            return run
        wait_for(lambda: trailing_disables() >= 10, DEADLINE,
                 what='ten disable frames in a row after kill -9')
        wait_for(lambda: controller.diag('command timeout'), DEADLINE, what='diagnostics')
    finally:
        if responder.poll() is None:
            os.killpg(responder.pid, signal.SIGKILL)


def test_deactivate_disables_and_activate_forwards_again(spawn, server, inverter, controller):
    bridge = start_bridge(spawn, server)
    wait_bridge_up(bridge, controller, inverter)
    controller.respond = True
    wait_for(lambda: enabled_commands(inverter), DEADLINE, what='enabled commands')
    client = controller.node.create_client(ChangeState, '/drive_bridge/change_state')
    assert client.wait_for_service(DEADLINE)

    def change(tid):
        fut = client.call_async(ChangeState.Request(transition=Transition(id=tid)))
        wait_for(fut.done, DEADLINE, what=f'transition {tid}')
        return fut.result().success

    late = controller.unanswered_seq()                  # published, never answered
    t0 = time.monotonic()
    assert change(Transition.TRANSITION_DEACTIVATE)
    k_inactive = inverter.k        # every sample from here on reaches an inactive bridge
    wait_for(lambda: any(not c.enable for c in inverter.commands_since(t0)), DEADLINE,
             what='disable frame at deactivate')
    t1 = time.monotonic()
    controller.command(late)       # valid but for the lifecycle: taken, not forwarded
    dropped(controller, late, 'bridge not active')
    assert not [c for c in enabled_commands(inverter, t1) if c.answers == late % 256]
    # Inactive, the bridge goes on taking samples (counted) and publishes none of them.
    taken = int(controller.value('samples'))
    wait_for(lambda: int(controller.value('samples')) >= taken + 20, DEADLINE,
             what='samples taken while inactive')
    assert not [s for s in controller.states if inverter.k_of(s.omega) >= k_inactive]
    wait_for(lambda: controller.diag('inactive'), DEADLINE, what='inactive diagnostics')
    controller.respond = True
    assert change(Transition.TRANSITION_ACTIVATE)
    t2 = time.monotonic()
    wait_for(lambda: enabled_commands(inverter, t2), DEADLINE, what='forwarding again')


def test_services_enable_disable_and_clear_faults_refusing_while_the_cause_persists(
        spawn, server, inverter, controller):
    """~/disable holds the drive (each sample answered with a disable frame for that
    sample, so the inverter keeps its pace), ~/enable lets the controller through again;
    a drive FAULT is latched and held until ~/clear_faults, which refuses while the cause
    persists (current flowing with the power stage off; no commands for a
    command_timeout fault) and says why; a bridge that is not configured refuses all
    three with the reason."""
    idle = spawn('drive_bridge', '--ros-args', '-r', '__node:=idle_bridge',
                 '-p', 'autostart:=false', '-p', 'interface:=remote',
                 '-p', f'channel:={server.url}')
    bridge = start_bridge(spawn, server, '-p', 'command_timeout:=0.2')
    wait_bridge_up(bridge, controller, inverter)
    inverter.status_every = 1
    controller.respond = True
    wait_for(lambda: len(enabled_commands(inverter)) > 20, DEADLINE, what='enabled commands')
    for name in ('enable', 'disable', 'clear_faults'):
        r = controller.call(f'/idle_bridge/{name}')
        assert not r.success and 'not configured' in r.message, (name, r.message)

    r = controller.call('/drive_bridge/disable')
    assert r.success and 'held disabled until ~/enable' in r.message, r.message
    t0 = time.monotonic()
    wait_for(lambda: len(inverter.commands_since(t0)) > 30, DEADLINE, what='held answers')
    held = inverter.commands_since(t0)[-20:]
    assert not [c for c in held if c.enable]
    answers = [c.answers for c in held]                 # one disable per sample, answering it
    assert len(set(answers)) >= 15, answers
    wait_for(lambda: 'disabled by ~/disable' in controller.now(), DEADLINE, what='WARN diagnostics')
    r = controller.call('/drive_bridge/enable')
    assert r.success, r.message
    t1 = time.monotonic()
    wait_for(lambda: len(enabled_commands(inverter, t1)) > 10, DEADLINE, what='enabled again')

    # An overcurrent trip reported by the drive: latched and held at the bridge.
    normal = inverter.sample_values
    inverter.sample_values = lambda k: (*normal(k)[:3], 20.0)     # 20 A keeps flowing
    inverter.state, inverter.faults = DriveState.FAULT, int(Fault.OVERCURRENT)
    wait_for(lambda: 'drive FAULT: overcurrent' in controller.now(), DEADLINE, what='FAULT latched')
    r = controller.call('/drive_bridge/enable')
    assert not r.success and 'clear_faults' in r.message, r.message
    wait_for(lambda: controller.states and controller.states[-1].i_q > 19.0, DEADLINE,
             what='the current seen by the bridge')
    r = controller.call('/drive_bridge/clear_faults')
    assert not r.success and 'persists' in r.message and 'overcurrent' in r.message, r.message
    t2 = time.monotonic()
    wait_for(lambda: len(inverter.commands_since(t2)) >= 20, DEADLINE, what='held answers')
    assert not enabled_commands(inverter, t2)           # still held: answers are disables
    inverter.sample_values = lambda k: (*normal(k)[:2], 0.0, 0.0)   # the current has decayed
    wait_for(lambda: controller.states[-1].i_q == 0.0, DEADLINE, what='the current gone')
    t3 = time.monotonic()
    r = controller.call('/drive_bridge/clear_faults')
    assert r.success and 'cleared' in r.message, r.message
    # the 0 -> 1 edge that clears the inverter's latch (can_helpers.Inverter follows the
    # DBC's rule): a disable frame, then the controller's enabling commands again
    wait_for(lambda: enabled_commands(inverter, t3), DEADLINE, what='the enabling edge')
    since = inverter.commands_since(t3)
    first_enable = next(i for i, c in enumerate(since) if c.enable)
    assert any(not c.enable for c in since[:first_enable])
    wait_for(lambda: 'running' in controller.now(), DEADLINE, what='running again')
    assert int(controller.value('faults_latched')) == 1

    # A command timeout fault while the controller is silent: its cause persists.
    timeouts = int(controller.value('command_timeouts'))
    controller.respond = False
    inverter.state, inverter.faults = DriveState.FAULT, int(Fault.COMMAND_TIMEOUT)
    wait_for(lambda: 'drive FAULT: command_timeout' in controller.now(), DEADLINE,
             what='command_timeout latched')
    wait_for(lambda: int(controller.value('command_timeouts')) > timeouts, DEADLINE,
             what='no commands for a command_timeout (the bridge counts it)')
    r = controller.call('/drive_bridge/clear_faults')
    assert not r.success and 'command_timeout' in r.message, r.message
    assert int(controller.value('faults_latched')) == 2
    assert idle.popen.poll() is None and bridge.popen.poll() is None
    assert 'Traceback' not in bridge.output() + idle.output()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_sends_a_disable_frame_after_it_and_nothing_enabled_follows(
        spawn, server, inverter, controller, sig):
    """The controller answers every sample right up to the signal (and after it), and
    both timeouts are far longer than the test: neither watchdog can send a disable
    frame once the first command is through, so a disable frame after that is the
    signal path's. All frames are counted in (the bridge's exit line says how many it
    sent), so "nothing enabled after the disable" is checked on every frame."""
    bridge = start_bridge(spawn, server, '-p', 'command_timeout:=60.0',
                          '-p', 'feedback_timeout:=60.0')
    wait_bridge_up(bridge, controller, inverter)
    controller.respond = True
    wait_for(lambda: len(enabled_commands(inverter)) > 50, DEADLINE, what='enabled commands')
    t_signal = time.monotonic()
    rc = bridge.stop(sig, timeout=DEADLINE)
    assert rc == 0, f'exit status {rc}\n{bridge.output()[-2000:]}'

    def disable_after_first_command():
        frames = [c for _, c in list(inverter.commands)]
        first_on = next(i for i, c in enumerate(frames) if c.enable)
        return any(not c.enable for c in frames[first_on:])
    wait_for(disable_after_first_command, DEADLINE,
             what=f'a disable frame after {signal.Signals(sig).name}')
    total = frames_sent_in_all(bridge)
    wait_for(lambda: len(inverter.commands) >= total, DEADLINE, what=f'all {total} frames')
    frames = list(inverter.commands)
    assert len(frames) == total
    first_on = next(i for i, (_, c) in enumerate(frames) if c.enable)
    j = next(i for i in range(first_on, total) if not frames[i][1].enable)
    assert frames[j][0] >= t_signal, 'a disable frame before the signal: the test is void'
    after = [c for _, c in frames[j:]]
    assert not [c for c in after if c.enable], 'an enabled command after the disable frame'
    assert all(c.u_d == c.u_q == 0.0 for c in after)
    assert 'Traceback' not in bridge.output()


@pytest.mark.parametrize('args, message', [
    (('-p', 'interface:=nosuch'), 'unknown python-can interface'),
    (('-p', 'interface:=remote', '-p', 'channel:=127.0.0.1:1'), 'URL ws://'),
    (('-p', 'dbc_file:=/nonexistent/x.dbc'), '/nonexistent/x.dbc: no such DBC file'),
    (('-p', 'command_timeout:=61.0'), 'command_timeout out of range'),
    (('-p', 'bitrate:=fast'), 'bitrate'),
    (('-p', 'reconnect_backoff_min:=1.0', '-p', 'reconnect_backoff_max:=0.5'),
     'reconnect_backoff_max: must be >= reconnect_backoff_min'),
])
def test_bad_parameters_exit_2_with_one_line(spawn, args, message):
    proc = spawn('drive_bridge', '--ros-args', *args)
    assert proc.popen.wait(60) == 2          # start-up alone can take long on a loaded machine
    errors = [line for line in proc.output().splitlines() if line.startswith('error:')]
    assert len(errors) == 1 and message in errors[0]


def test_parameter_defaults_match_config_file():
    """config/drive_bridge.yaml is generated from the dataclasses: every default, once."""
    from pmsm_control.drive_can.link import LinkConfig
    from pmsm_control.node_params import defaults, load_params_file
    from pmsm_control.nodes.drive_bridge import parameter_specs, render_params_yaml
    path = REPO / 'config' / 'drive_bridge.yaml'
    assert path.read_text() == render_params_yaml(), \
        'regenerate: python -m pmsm_control.nodes.drive_bridge yaml'
    values = load_params_file(path, 'drive_bridge')
    assert values == defaults(parameter_specs())
    assert values['command_timeout'] == LinkConfig().command_timeout
    for s in parameter_specs():
        assert s.description and s.type in ('double', 'integer', 'bool', 'string'), s
        if s.range is not None:
            assert s.range[0] <= s.default <= s.range[1], s


def test_parameters_at_run_time_timeouts_yes_bus_no(spawn, server, inverter, controller):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    bridge = start_bridge(spawn, server)
    wait_bridge_up(bridge, controller, inverter)
    client = AsyncParameterClient(controller.node, 'drive_bridge')
    assert client.wait_for_services(DEADLINE)

    def set_one(name, value):
        fut = client.set_parameters([Parameter(name, value=value)])
        wait_for(fut.done, DEADLINE, what=f'set {name}')
        return fut.result().results[0]

    assert set_one('command_timeout', 0.05).successful
    r = set_one('channel', 'ws://127.0.0.1:1/')
    assert not r.successful and 'takes effect at configure' in r.reason
    r = set_one('feedback_timeout', 61.0)
    assert not r.successful and 'feedback_timeout' in r.reason
    r = set_one('reconnect_backoff_max', 0.05)
    assert not r.successful and 'must be >= reconnect_backoff_min' in r.reason


def test_missing_socketcan_interface_is_reported_and_retried(spawn, controller):
    bridge = spawn('drive_bridge', '--ros-args', '-p', 'interface:=socketcan',
                   '-p', 'channel:=nosuchcan9', '-p', 'diagnostics_period:=0.2',
                   '-p', 'reconnect_backoff_max:=0.2')
    wait_for(lambda: controller.diag('CAN bus down'), DEADLINE, what='bus down diagnostics')
    status = controller.diag('CAN bus down')
    assert status.level == b'\x02' and "no network interface 'nosuchcan9'" in status.message
    assert 'sudo ip link' in status.message                  # says how to create it
    assert bridge.popen.poll() is None                       # keeps retrying

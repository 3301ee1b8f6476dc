"""speed_controller: the sampled speed loop as a ROS 2 node (thin adapter over the core).

One /drive/state sample in -> one step of the core's ``SpeedLoop``
(control/speed_loop.py: seq, stale state, restart, setpoint, faults, the law) ->
one /drive/command out, in the subscription callback itself (no timer in the loop
path: the drive's sample clock is the loop clock, DESIGN.md "Timing of one sample").
Parameters are generated from the dataclasses (control/speed_controller_params.py).
Inside drive_stack the bridge calls the loop directly (``connect_direct``): no
message on the loop path, the topics only for observers. For observers that read
standard messages (Foxglove, PlotJuggler) it also publishes sensor_msgs/JointState on
joint_states: the rotor's unwrapped angle, speed and estimated torque
(control/joint_state.py). ~/observed carries every answered sample in batches
(nodes/observed.py): for subscribers in other processes, which at one message per
sample cost the loop thread. See docs/speed_controller.md.

    ros2 run pmsm_control speed_controller --ros-args --params-file config/speed_controller.yaml
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from pmsm_control.config_errors import EXIT_BAD_INPUT, ConfigError
from pmsm_control.control.base import Measurement, Reference
from pmsm_control.control.joint_state import JointPosition, electromagnetic_torque
from pmsm_control.control.loop_timing import TimeStats
from pmsm_control.control.registry import CONTROLLERS
from pmsm_control.control.speed_controller_params import build_config, parameter_specs
from pmsm_control.control.speed_loop import SpeedLoop
from pmsm_control.drive_interface import (COMMAND_TOPIC, STATE_TOPIC, DriveCommand,
                                          DriveFeedback, fault_names)
from pmsm_control.nodes.ros_msgs import (DIAGNOSTICS_QOS, LOOP_PUBLISHER_QOS, LOOP_QOS,
                                         OBSERVED_QOS, SETPOINT_QOS, JointStateBytes,
                                         LayoutError, command_msg, command_serializer,
                                         command_values, diag_name, drain, feedback_from_state,
                                         float64_serializer, node_time, steady_timer)
from pmsm_control.nodes.observed import ObservedBatch
from pmsm_control.nodes.ros_params import declare

#: loop-only settings: a change needs no new law
_LOOP_ONLY = frozenset({'state_timeout', 'speed_limit', 'joint_name', 'publish_observed',
                        'observed_batch'})
THROTTLE_S = 1.0     # throttled warnings: at most one per second per kind
OPERATOR_TOPICS = ('speed', 'iq', 'id', 'd1_hat')     # relative: in the node's namespace
#: the rotor as a joint (control/joint_state.py); relative, as joint_state_broadcaster's
JOINT_STATES_TOPIC = 'joint_states'


class SpeedController(Node):
    """Subscribes /speed_ref, /drive/state; publishes /drive/command, operator topics and
    joint_states."""

    def __init__(self, warm_up: bool = True, **node_kwargs):
        """``warm_up=False`` skips compiling the laws not in use (embedding, tests)."""
        super().__init__('speed_controller', **node_kwargs)
        self._values = declare(self, parameter_specs())
        config = build_config(self._values)          # ConfigError: main() exits 2
        if warm_up:
            self._warm_up_kernels(config)
        self._throttle: dict[str, float] = {}
        self.loop = SpeedLoop(config, self._on_event)
        self.loop_time = TimeStats()
        self._last_reason = ''
        self.cmd_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC,
                                              LOOP_PUBLISHER_QOS)
        self.op_pub = [self.create_publisher(Float64, name, OBSERVED_QOS)
                       for name in OPERATOR_TOPICS]
        self.joint_pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, OBSERVED_QOS)
        # every answered sample in batches (nodes/observed.py): the cheap way to watch
        # the loop from another process
        self.observed_pub = self.create_publisher(Float64MultiArray, '~/observed', OBSERVED_QOS)
        self._observed = ObservedBatch(config.loop.observed_batch)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        # Observers get serialized messages (no Python message per sample).
        self._command_bytes = command_serializer()
        self._float64_bytes = float64_serializer()
        self._joint_bytes = JointStateBytes(config.loop.joint_name)
        self._joint = JointPosition(config.loop.control_period)
        self._clock = self.get_clock()
        # Under composition (nodes/drive_stack.py) the drive's samples arrive on the
        # bridge's CAN thread while this node's executor runs the other callbacks: one
        # lock makes each sample, stale check, setpoint and law swap whole.
        self._loop_lock = threading.RLock()
        self._write: Callable[[DriveCommand], None] | None = None   # composed: to the bridge
        self._state_sub = self.create_subscription(Float64MultiArray, STATE_TOPIC,
                                                   self._on_state, LOOP_QOS)
        self.create_subscription(Float64, 'speed_ref', self._on_speed_ref, SETPOINT_QOS)
        # The stale-state watchdog is a plain thread, not an executor timer: at the
        # default state_timeout it wakes 200 times a second, and each executor wake-up
        # walks every entity of every node in the process under the GIL (inside
        # drive_stack, three nodes); a thread's Event.wait costs microseconds.
        self._stop_watchdog = threading.Event()
        self._watchdog = threading.Thread(target=self._watch_state, name='state-watchdog',
                                          daemon=True)
        self._watchdog.start()
        steady_timer(self, 1.0, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f'controller {config.loop.controller}, Ts {config.loop.control_period:g} s, '
            f'waiting for {STATE_TOPIC}')

    # the core's state, for diagnostics and tests
    @property
    def config(self):
        return self.loop.config

    @property
    def law(self):
        return self.loop.law

    @property
    def count(self) -> dict:
        return self.loop.count

    # -- set-up ---------------------------------------------------------------
    def _warm_up_kernels(self, config) -> None:
        """Compile (or load from numba's cache) every kernel now, not in the loop.

        A live switch to another controller must not stall one sample by a JIT
        compile; each law is stepped once on a throw-away instance. A law that the
        current parameters cannot build (e.g. the PI cascade's speed_period is no
        multiple of control_period) is only reported: a switch to it is rejected.
        """
        meas = Measurement(0.0, 0.0, 0.0)
        for name in CONTROLLERS:
            try:
                law = config.make_controller(name)
                law.step(meas, Reference(0.0))
                # and the predictor (control/delay.py), which auto or a live switch of
                # delay_compensation starts in the middle of a run
                law.delay_compensation = True
                law.step(meas, Reference(0.0))
            except (ConfigError, ValueError) as exc:
                if name == config.loop.controller:
                    raise
                self.get_logger().warning(f'controller {name} unavailable with these '
                                          f'parameters ({exc}); a switch to it is rejected')
        config.make_shaper().step(0.0)

    def _on_event(self, level: str, text: str, throttle_key: str | None) -> None:
        """The core's events -> this node's log (at most one per second per kind)."""
        if throttle_key is not None:
            now = time.monotonic()
            if now - self._throttle.get(throttle_key, -THROTTLE_S) < THROTTLE_S:
                return
            self._throttle[throttle_key] = now
        log = self.get_logger()       # one call site per severity (rclpy requires it)
        if level == 'error':
            log.error(text)
        elif level == 'warning':
            log.warning(text)
        else:
            log.info(text)

    # -- composition (nodes/drive_stack.py) -------------------------------------------
    def connect_direct(self, write: Callable[[DriveCommand], None]
                       ) -> Callable[[DriveFeedback], None]:
        """Take drive samples by direct call instead of the /drive/state subscription.

        For a container that also holds the drive_bridge: the subscription is removed;
        the returned callable takes each DriveFeedback (from any thread), and every
        command goes to ``write`` (the bridge, on to the drive) before it is published
        on /drive/command for observers.
        """
        self._disconnect()
        self._write = write
        return self.on_feedback

    def connect_intra_process(self, send_command: Callable[[Float64MultiArray], None]
                              ) -> Callable[[Float64MultiArray], None]:
        """The same, with messages on the loop path: the returned callable takes
        /drive/state messages and ``send_command`` gets /drive/command messages (the
        way drive_stack wired the loop before ``connect_direct``; benchmark baseline)."""
        self._disconnect()
        self._write = lambda cmd: send_command(command_msg(cmd))
        return self._on_state

    def _disconnect(self) -> None:
        if self._state_sub is not None:
            self.destroy_subscription(self._state_sub)
            self._state_sub = None

    # -- the loop (one call per drive sample) -----------------------------------
    def _on_state(self, msg: Float64MultiArray) -> None:
        """A /drive/state message (subscription, or the message path of a container)."""
        t0 = time.perf_counter_ns()
        try:
            fb = feedback_from_state(msg)
        except LayoutError as exc:
            with self._loop_lock:
                self.loop.count['bad_layout'] += 1
            self._on_event('warning', f'{STATE_TOPIC} dropped: {exc}', 'bad_layout')
            return
        self._sample(fb, t0)

    def on_feedback(self, fb: DriveFeedback) -> None:
        """One drive sample by direct call (``connect_direct``); any thread."""
        self._sample(fb, time.perf_counter_ns())

    def _sample(self, fb: DriveFeedback, t0: int) -> None:
        with self._loop_lock:
            now = node_time(self._clock)
            cmd = self.loop.update(fb, now)
            if cmd is None:
                return
            self._write_command(cmd)
            self.loop_time.add(time.perf_counter_ns() - t0)
            loop = self.loop
            if self._observed.size:
                msg = self._observed.add(fb.seq, now, loop.law.reference.w, fb.omega, fb.i_d,
                                         fb.i_q, loop.d1_hat, cmd.u_d, cmd.u_q)
                if msg is not None:
                    self.observed_pub.publish(msg)
            if not loop.config.loop.publish_observed:
                return
            # Operator topics after the command: they must not delay the inverter.
            f64, pubs = self._float64_bytes, self.op_pub
            pubs[0].publish(f64(fb.omega))
            pubs[1].publish(f64(fb.i_q))
            pubs[2].publish(f64(fb.i_d))
            pubs[3].publish(f64(self.loop.d1_hat))
            self.joint_pub.publish(self._joint_bytes(
                round(now * 1e9), self._joint.update(fb.seq, fb.theta, fb.omega), fb.omega,
                electromagnetic_torque(self.loop.config.motor, fb.i_d, fb.i_q)))

    def _write_command(self, cmd: DriveCommand) -> None:
        """To the drive: the bridge first where composed; /drive/command either way."""
        if self._write is not None:
            self._write(cmd)
            if not self.loop.config.loop.publish_observed:
                return                  # composed: /drive/command is for observers only
        self.cmd_pub.publish(self._command_bytes(*command_values(cmd)))

    # -- setpoints ------------------------------------------------------------
    def _on_speed_ref(self, msg: Float64) -> None:
        with self._loop_lock:
            self.loop.set_setpoint(msg.data)

    # -- stale state (watchdog thread, off the loop path) ------------------------
    def _watch_state(self) -> None:
        # Detection within 1.25 state_timeout; never busier than 1 kHz.
        while not self._stop_watchdog.wait(max(self.config.loop.state_timeout / 4.0, 1e-3)):
            try:
                self._check_stale()
            except Exception:  # noqa: BLE001 - context shut down under us at exit
                if self._stop_watchdog.is_set() or not self.context.ok():
                    return
                raise

    def _check_stale(self) -> None:
        with self._loop_lock:
            cmd = self.loop.check_stale(node_time(self._clock))
            if cmd is not None:
                self._write_command(cmd)
                self._flush_observed()       # the drive went silent: the rows so far

    def _flush_observed(self) -> None:
        msg = self._observed.take()
        if msg is not None:
            self.observed_pub.publish(msg)

    def destroy_node(self):
        self._stop_watchdog.set()
        if self._watchdog.is_alive() and self._watchdog is not threading.current_thread():
            self._watchdog.join(1.0)
        return super().destroy_node()

    def disable_drive(self, why: str = '') -> None:
        """Publish zero voltage with enable=0 (shutdown); nothing if never talked to a drive."""
        with self._loop_lock:
            self._flush_observed()           # the last rows, before the node goes
            cmd = self.loop.disable_command(node_time(self._clock))
            if cmd is None:
                return
            if why:
                self.get_logger().info(f'{why}: zero voltage, enable=0')
            self._write_command(cmd)

    # -- parameters -----------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate a change by building the new law off-line; apply it whole or not at all."""
        # Only our own parameters; rclpy's (use_sim_time, ...) pass through untouched.
        params = [p for p in params if p.name in self._values]
        if not params:
            return SetParametersResult(successful=True)
        values = dict(self._values)
        for p in params:
            values[p.name] = p.value
        changed = {p.name for p in params if self._values.get(p.name) != p.value}
        try:
            config = build_config(values)
            law = self.loop.build_law(config) if changed - _LOOP_ONLY else None
        except (ConfigError, ValueError) as exc:
            with self._loop_lock:
                self.loop.count['param_changes_rejected'] += 1
            self._last_reason = str(exc)
            self.get_logger().warning(f'parameter change rejected: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        self._values = values
        joint_bytes = JointStateBytes(config.loop.joint_name) if 'joint_name' in changed \
            else None
        with self._loop_lock:
            self.loop.reconfigure(config, law)    # a new law: taken over at the next sample
            if joint_bytes is not None:
                self._joint_bytes = joint_bytes
            if 'observed_batch' in changed:
                self._flush_observed()
                self._observed = ObservedBatch(config.loop.observed_batch)
            self.loop.count['param_changes_applied'] += 1
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{n}={values[n]!r}' for n in sorted(changed)))
        return SetParametersResult(successful=True)

    # -- diagnostics ----------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        loop = self.loop
        lp50, lmax = self.loop_time.window_us()
        sp50, smax = loop.step_time.window_us()
        ltp50, ltp99 = self.loop_time.total_us(0.5, 0.99)
        stp50, stp99 = loop.step_time.total_us(0.5, 0.99)
        state = loop.status()
        level = {'waiting': DiagnosticStatus.WARN, 'stale': DiagnosticStatus.ERROR,
                 'drive_not_enabled': DiagnosticStatus.WARN}.get(state, DiagnosticStatus.OK)
        ds = loop.drive_state
        values = dict(loop.count)
        values.update(
            state=state, active_controller=type(loop.law.controller).name or
            loop.config.loop.controller, pending_change=loop.law.pending,
            delay_compensation=loop.law.controller.delay_compensation,
            setpoint=loop.setpoint, shaped_reference=loop.law.reference.w,
            loop_time_p50_us=lp50, loop_time_max_us=lmax,
            step_time_p50_us=sp50, step_time_max_us=smax,
            loop_time_total_p50_us=ltp50, loop_time_total_p99_us=ltp99,
            step_time_total_p50_us=stp50, step_time_total_p99_us=stp99,
            drive_state=ds.name if ds is not None else 'None',
            drive_faults=','.join(fault_names(loop.faults)),
            last_rejection=self._last_reason)
        status = DiagnosticStatus(
            level=level, name=f'{diag_name(self)}: control loop', hardware_id='',
            message=state, values=[KeyValue(key=k, value=_fmt(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def _executor():
    """EventsExecutor where it works (about 3x less latency, docs/platform.md)."""
    try:
        if os.environ.get('PMSM_EXECUTOR') == 'single':
            return SingleThreadedExecutor()
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except Exception:  # noqa: BLE001 - any failure: fall back to the standard one
        return SingleThreadedExecutor()


def main(args=None) -> int:
    # rclpy's own SIGINT/SIGTERM handlers shut the context down from inside the
    # signal, and EventsExecutor.spin() (rclpy 7.1.6) then never returns: the node
    # could not be stopped. Instead a Python handler sets a flag and the loop below
    # spins in short slices, so SIGINT/SIGTERM end it cleanly, with a last command.
    from pmsm_control.nodes.stacks import dump_stacks_on_signal
    dump_stacks_on_signal()            # kill -USR1: every thread's stack to stderr
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = SpeedController()
    except (ConfigError, ParameterException) as exc:
        # One clear line naming the parameter; the drive was never commanded.
        print(f'error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return EXIT_BAD_INPUT
    executor = _executor()
    executor.add_node(node)
    try:
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
        node.disable_drive('node stopping')
        drain([node], 2.0)             # observers get every sample before the node goes
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())

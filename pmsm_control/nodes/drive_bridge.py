"""drive_bridge: the inverter's CAN frames <-> /drive/state and /drive/command.

A lifecycle node (rclpy.lifecycle) over ``drive_can.link.DriveLink``:

    unconfigured --configure--> inactive --activate--> active
    configure   loads the DBC, opens the bus (retried with backoff if it fails),
                starts the reader and watchdog threads; the drive is held disabled
    activate    commands reach the drive; /drive/state is published
    deactivate  disable frame, drive held disabled again
    cleanup / shutdown   disable frame, bus closed

Services (std_srvs/srv/Trigger), each answering ``success`` and a ``message`` that
says what it did or why it could not act:

    ~/enable        the controller's commands reach the drive again (after ~/disable)
    ~/disable       hold the drive disabled (each sample answered with a disable frame)
    ~/clear_faults  reset a latched drive FAULT; refused while its cause persists

With ``autostart`` (default) the node configures and activates itself, so that
``ros2 run pmsm_control drive_bridge`` just works. SIGINT/SIGTERM send a disable
frame before the process exits (its last log line says how many, and how many CAN
frames it sent in all). One /drive/state per inverter sample (both
feedback frames with the same counter, plus the latest DriveStatus), published
from the CAN reader thread itself (no executor hop); seq is the unwrapped
inverter counter (seq mod 256 = the counter, also across feedback timeouts; a
resent sample, same counter again, is published again with the same seq), stamp
the ROS time at reception. Each /drive/command becomes
one DriveCommand frame whose ``answers`` is seq mod 256 (DESIGN.md, "Timing of
one sample"). See docs/drive_bridge.md.

    ros2 run pmsm_control drive_bridge --ros-args -p interface:=socketcan -p channel:=vcan0
"""
from __future__ import annotations

import signal
import sys
import threading
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State, TransitionCallbackReturn
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from pmsm_control import node_params
from pmsm_control.config_errors import EXIT_BAD_INPUT, ConfigError
from pmsm_control.drive_can.bus import BusOpenError, frames_heard
from pmsm_control.drive_can.link import DriveLink, LinkConfig
from pmsm_control.node_params import param_range
from pmsm_control.drive_can.protocol import DriveProtocol, ProtocolError, Sample, Status
from pmsm_control.drive_interface import (COMMAND_TOPIC, STATE_TOPIC, DriveCommand,
                                          DriveFeedback, DriveState, fault_names)
from pmsm_control.nodes.ros_params import declare
from pmsm_control.nodes.ros_msgs import (DIAGNOSTICS_QOS, LOOP_PUBLISHER_QOS, LOOP_QOS,
                                         LayoutError, command_from_msg, diag_name, drain,
                                         node_time, state_msg, state_serializer, state_values,
                                         steady_timer)

NODE_NAME = 'drive_bridge'
#: take effect at configure (the bus is opened with them)
_BUS_PARAMS = ('interface', 'channel', 'bitrate', 'dbc_file', 'node_id', 'node_id_check',
               'realtime_priority')


@dataclass(frozen=True)
class BridgeSettings:
    """The bridge's own parameters; the link's are LinkConfig's (drive_can/link.py)."""

    autostart: bool = True  # configure and activate at start-up
    dbc_file: str = ''  # protocol DBC; empty: the installed config/pmsm_drive.dbc
    node_id: int = field(default=0, metadata=param_range(0, 7, 1))  # the drive's CAN node ID (one per axis on a bus): every frame ID is the DBC's + 2 x node_id (docs/can_protocol.md)
    node_id_check: float = field(default=0.1, metadata=param_range(0.0, 10.0))  # [s] configure listens this long for another controller's DriveCommand on this node ID and refuses to start if it hears one; 0: no check
    diagnostics_period: float = field(default=1.0, metadata=param_range(0.05, 60.0))  # [s] between /diagnostics reports (and on every change)
    publish_observed: bool = True  # publish /drive/state where the controller takes the samples directly (drive_stack); false: not published there (recorders see no drive samples; the loop is the same). Standalone it is the loop and always published


#: the parameters: the bridge's settings and the link's, all at the top level
SECTIONS = {'': (BridgeSettings, LinkConfig)}


@lru_cache(maxsize=1)
def parameter_specs():
    return node_params.specs(SECTIONS)


def link_config(values: dict) -> LinkConfig:
    """LinkConfig from parameter values; ConfigError names the bad parameter."""
    return node_params.build(values, SECTIONS, parameter_specs())[''][1]


def render_params_yaml() -> str:
    """config/drive_bridge.yaml (checked by a test)."""
    return node_params.render_yaml(NODE_NAME, parameter_specs(), 'docs/drive_bridge.md',
                                   'pmsm_control.nodes.drive_bridge')


class DriveBridge(LifecycleNode):
    """See the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        declare(self, parameter_specs())
        self._publish_observed = self.get_parameter('publish_observed').value
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.link: DriveLink | None = None
        self.proto: DriveProtocol | None = None
        self._state_pub = None
        self._active = False
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._diag_lock = threading.Lock()
        self._cmd_sub = self.create_subscription(Float64MultiArray, COMMAND_TOPIC,
                                                 self._on_command, LOOP_QOS)
        self._diag_timer = None
        self._direct = None          # composed: the controller's loop, called per sample
        self._intra_state = None     # composed with messages on the loop path (baseline)
        self._state_bytes = state_serializer()
        self._clock = self.get_clock()
        self.bad_commands = 0
        self.last_command_drop = ''
        for name, act in (('enable', DriveLink.enable), ('disable', DriveLink.disable),
                          ('clear_faults', DriveLink.clear_faults)):
            self.create_service(Trigger, f'~/{name}', self._service(name, act))

    # ---- services -------------------------------------------------------------------
    def _service(self, name: str, act: Callable[[DriveLink], tuple[bool, str]]):
        def call(request, response):
            link = self.link
            if link is None:
                response.success, response.message = False, (
                    'not configured: the bridge has no CAN bus yet (lifecycle '
                    'unconfigured); configure and activate it first')
            else:
                response.success, response.message = act(link)
            if response.success:     # one call site per severity (rclpy)
                self.get_logger().info(f'~/{name}: {response.message}')
            else:
                self.get_logger().warning(f'~/{name} refused: {response.message}')
            self._publish_diagnostics()
            return response
        return call

    # ---- parameters -----------------------------------------------------------------
    def values(self) -> dict:
        return {s.name: self.get_parameter(s.name).value for s in parameter_specs()}

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = self.values()
        for p in params:
            if p.name in _BUS_PARAMS and self.link is not None:
                return SetParametersResult(successful=False, reason=(
                    f'{p.name}: takes effect at configure; deactivate and clean up first'))
            values[p.name] = p.value
        try:
            link_config(values)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if self.link is not None:   # timeouts: take effect now
            self.link.config = link_config(values)
        self._publish_observed = values['publish_observed']
        return SetParametersResult(successful=True)

    # ---- lifecycle ------------------------------------------------------------------
    def on_configure(self, state: State) -> TransitionCallbackReturn:
        try:
            cfg = link_config(self.values())
            self.proto = DriveProtocol(self.get_parameter('dbc_file').value or None,
                                       self.get_parameter('node_id').value)
        except (ConfigError, ProtocolError) as exc:
            self.get_logger().error(f'configure failed: {exc}')
            self.config_error = str(exc)
            return TransitionCallbackReturn.FAILURE
        self._state_pub = self.create_lifecycle_publisher(Float64MultiArray, STATE_TOPIC,
                                                          LOOP_PUBLISHER_QOS)
        clash = self._node_id_clash(cfg)        # before this bridge sends anything
        if clash is not None:
            self.get_logger().error(f'configure failed: {clash}')
            self.config_error = clash
            return TransitionCallbackReturn.FAILURE
        self.link = DriveLink(cfg, self.proto, self._on_sample, self._publish_diagnostics)
        self.link.start()
        if self.link.priority_error:
            self.get_logger().warning(f'realtime_priority: {self.link.priority_error}')
        if self.link.bus_open:
            self.get_logger().info(f'CAN bus {cfg.interface}:{cfg.channel} open '
                                   f'(DBC {self.proto.path})')
        else:
            self.get_logger().error(f'{self.link.bus_down_reason}; retrying with backoff')
        period = self.get_parameter('diagnostics_period').value
        self._diag_timer = steady_timer(self, period, self._publish_diagnostics)
        return TransitionCallbackReturn.SUCCESS

    def _node_id_clash(self, cfg) -> str | None:
        """Two controllers on one node ID would both drive one inverter: listen
        ``node_id_check`` s, sending nothing (a disable frame from this bridge would stop
        the other axis's drive), for DriveCommand frames on this node's ID; the reason
        if another controller is there. A bus that cannot be opened now is the link's
        to retry (not checked)."""
        wait = self.get_parameter('node_id_check').value
        if wait <= 0:
            return None
        try:
            cmd = self.proto.command_id
            heard = frames_heard(cfg.interface, cfg.channel, cfg.bitrate,
                                 {cmd: self.proto.length(cmd)}, wait)
        except BusOpenError:
            return None
        if not heard:
            return None
        n = self.proto.node_id
        return (f'node_id {n}: another controller already sends DriveCommand '
                f'(0x{self.proto.command_id:03X}) on {cfg.interface} {cfg.channel}; two axes '
                f'on one bus need distinct node IDs (parameter node_id, 0..{self.proto.max_node_id})')

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        self._active = True
        self.link.set_forwarding(True)
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self._active = False
        self.link.set_forwarding(False)
        return super().on_deactivate(state)

    def _close(self) -> None:
        self._active = False
        if self.link is not None:
            self.link.stop()
            self._publish_diagnostics()
            self.link = None
        if self._diag_timer is not None:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = None
        if self._state_pub is not None:
            self.destroy_lifecycle_publisher(self._state_pub)
            self._state_pub = None

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def emergency_disable(self) -> None:
        """Signal path: a disable frame now, whatever the lifecycle state."""
        if self.link is not None:
            self.link.forwarding = False
            self.link.send_disable()

    # ---- start and stop (main() and the drive_stack container) ------------------------
    def autostart(self) -> str | None:
        """configure + activate; the reason if configure failed (the node stays unconfigured)."""
        self.trigger_configure()
        if self.link is None:
            return getattr(self, 'config_error', 'configure failed')
        self.trigger_activate()
        return None

    def finish(self) -> None:
        """Exit path: a disable frame now, then shutdown (disable again, bus closed)."""
        self.emergency_disable()
        if self._state_machine.current_state[1] in ('unconfigured', 'inactive', 'active'):
            self.trigger_shutdown()

    # ---- composition (nodes/drive_stack.py) --------------------------------------------
    def connect_direct(self, on_feedback: Callable[[DriveFeedback], None]) -> None:
        """Hand each drive sample to ``on_feedback`` by direct call, in the CAN reader
        thread, before /drive/state is published (recorders still see it); the
        controller answers through ``write_command``. The /drive/command subscription is
        removed (commands published by other nodes are then not forwarded)."""
        self._disconnect()
        self._direct = on_feedback

    def connect_intra_process(self, on_state: Callable[[Float64MultiArray], None]) -> None:
        """The same with messages on the loop path: ``on_state`` gets each /drive/state
        message and ``take_command`` takes /drive/command messages (benchmark baseline)."""
        self._disconnect()
        self._intra_state = on_state

    def _disconnect(self) -> None:
        if self._cmd_sub is not None:
            self.destroy_subscription(self._cmd_sub)
            self._cmd_sub = None

    def write_command(self, cmd: DriveCommand) -> None:
        """One command to the drive (the composed controller's write); any thread."""
        link = self.link
        if link is None:
            return
        reason = link.command(cmd.seq, cmd.u_d, cmd.u_q, cmd.enable)
        if reason is not None:
            self.last_command_drop = reason

    def take_command(self, msg: Float64MultiArray) -> None:
        """One /drive/command message by direct call (connect_intra_process); any thread."""
        self._on_command(msg)

    # ---- data path ------------------------------------------------------------------
    def _on_sample(self, seq: int, s: Sample, st: Status, t_rx: float) -> None:
        """Reader thread: one consistent inverter sample -> the loop, then /drive/state."""
        pub = self._state_pub
        if pub is None or not self._active:
            return
        state = st.state if isinstance(st.state, DriveState) else None
        fb = DriveFeedback(seq, node_time(self._clock), s.omega, s.theta, s.i_d, s.i_q,
                           st.u_dc, state, st.faults, self.link.applied_seq(s.applied, seq))
        if self._direct is not None:
            self._direct(fb)              # the controller answers before anyone else looks
            if not self._publish_observed:
                return
        elif self._intra_state is not None:
            msg = state_msg(fb)
            self._intra_state(msg)
            pub.publish(msg)
            return
        pub.publish(self._state_bytes(*state_values(fb)))

    def _on_command(self, msg: Float64MultiArray) -> None:
        if self.link is None:
            return
        try:
            cmd = command_from_msg(msg)
        except LayoutError as exc:
            self._bad_command(str(exc))
            return
        self.write_command(cmd)

    def _bad_command(self, reason: str) -> None:
        """A /drive/command that cannot be used: counted, dropped (the watchdog runs on)."""
        self.bad_commands += 1
        self.last_command_drop = reason
        self.get_logger().warning(f'/drive/command dropped: {reason}',
                                  throttle_duration_sec=1.0)

    # ---- diagnostics ----------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        link = self.link
        with self._diag_lock:
            msg = DiagnosticArray()
            msg.header.stamp = self.get_clock().now().to_msg()
            # named by the node's full name: several axes report on the one /diagnostics
            status = DiagnosticStatus(name=f'{diag_name(self)}: CAN drive link',
                                      hardware_id=self.get_parameter('channel').value)
            values = {'lifecycle': 'active' if self._active else
                      ('inactive' if link else 'unconfigured'),
                      'bad_commands': self.bad_commands,
                      'last_command_drop': self.last_command_drop}
            if link is None:
                status.level, status.message = DiagnosticStatus.STALE, 'not configured'
            else:
                level, text = link.health()
                status.level, status.message = bytes([level]), text
                values.update(link.counters)
                values['bus_open'] = link.bus_open
                values['enabled'] = link.user_enabled
                values['fault_latched'] = ('none' if link.fault_latched is None else
                                           ','.join(fault_names(link.fault_latched)) or 'yes')
                values['last_error'] = link.last_error
                values['realtime_priority'] = (
                    f"{link.config.realtime_priority} (not applied: {link.priority_error})"
                    if link.priority_error else link.config.realtime_priority)
                st = link.status
                if st is not None:
                    values.update(drive_state=getattr(st.state, 'name', str(st.state)),
                                  drive_faults=','.join(fault_names(st.faults)) or 'none',
                                  u_dc=f'{st.u_dc:.2f}')
                lat = link.latency_percentiles()
                if lat is not None:
                    values.update(latency_p50_ms=f'{lat[0] * 1e3:.3f}',
                                  latency_p99_ms=f'{lat[1] * 1e3:.3f}',
                                  latency_max_ms=f'{lat[2] * 1e3:.3f}')
            status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
            msg.status = [status]
            try:
                self._diag_pub.publish(msg)
            except Exception:  # noqa: BLE001 - context already shut down at exit
                pass


def main(args=None) -> int:
    """Entry point (``ros2 run pmsm_control drive_bridge``); exits 2 on bad parameters."""
    # Own signal handling: the disable frame must go out before rclpy shuts down.
    from pmsm_control.nodes.stacks import dump_stacks_on_signal
    dump_stacks_on_signal()            # kill -USR1: every thread's stack to stderr
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        node = DriveBridge()
    except ParameterException as exc:   # an override out of range or of the wrong type
        print(f'error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return EXIT_BAD_INPUT
    # SingleThreadedExecutor, not rclpy.experimental.EventsExecutor: with rclpy 7.1.6
    # the EventsExecutor stalls when other threads publish (the CAN reader publishes
    # /drive/state, the watchdog /diagnostics; measured, docs/drive_bridge.md). The
    # latency-critical state path does not go through the executor anyway.
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    code = 0
    if node.get_parameter('autostart').value:
        error = node.autostart()
        if error is not None:
            print(f'error: {error}', file=sys.stderr)
            code = EXIT_BAD_INPUT
            stop.set()
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        link = node.link
        disables = link.counters['disable_frames'] if link is not None else 0
        node.emergency_disable()    # the drive first
        drain([node], 2.0)          # then observers get every sample before the node goes
        node.finish()
        if link is not None:        # what went out, for the operator (and the tests)
            node.get_logger().info(
                f"stopped: {link.counters['disable_frames'] - disables} disable frame(s) "
                f"sent at exit, {link.counters['tx_frames']} CAN frames sent in all")
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':  # regenerate the YAML: python -m pmsm_control.nodes.drive_bridge yaml
    if sys.argv[1:] == ['yaml']:
        print(render_params_yaml(), end='')
        sys.exit(0)
    sys.exit(main())

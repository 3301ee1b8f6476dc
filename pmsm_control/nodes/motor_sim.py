"""motor_sim: a simulated PMSM inverter on the CAN bus (docs/motor_sim.md).

It speaks the inverter side of config/pmsm_drive.dbc (drive_can/protocol.py) on a
python-can bus and behaves like the drive a real bridge would talk to: the
core's ``Inverter`` (model/inverter.py: the plant of eqs. (1)-(4), power stage,
watchdog, current trip) clocked by ``RealtimeLoop`` or ``LockstepLoop``
(model/sim_loop.py). The clock runs in its own thread, not in a ROS timer: the
inverter's period must not wait on the executor. ROS carries only what a test
rig adds to a drive: the load torque (/load_torque, a dynamometer), the lockstep
hold point (/motor_sim/run_until), the true plant state (/motor_sim/true_state,
for diagnostics and the closed_loop trace), /diagnostics and, in lockstep, the
simulated time: /clock at t = k Ts (rosgraph_msgs/Clock), published when the
simulation reaches t_k, before sample k goes out (also while held before it), so
that nodes with use_sim_time, and a recorder, stamp with the simulated time.

The drive (``drive.profile`` and inline ``drive.*`` values, model/drive.py): the
feedback frames carry what that drive *measures* (encoder angle, estimated speed,
sensed currents), as a real inverter's do; /motor_sim/true_state keeps the truth.

    ros2 run pmsm_control motor_sim --ros-args -p interface:=socketcan -p channel:=vcan0
"""
from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64, Float64MultiArray

from pmsm_control.config_errors import EXIT_BAD_INPUT, ConfigError
from pmsm_control.config_files import package_config
from pmsm_control.drive_can.bus import (BusOpenError, close_bus, frames_heard, open_bus,
                                        to_message)
from pmsm_control.drive_can.counters import CounterError, CounterTracker
from pmsm_control.drive_can.protocol import DriveProtocol, ProtocolError
from pmsm_control.drive_interface import COUNTER_MODULO, DriveState, Fault, fault_names
from pmsm_control.model.inverter import Inverter
from pmsm_control.model.params import load_motor_file
from pmsm_control.model.sim_loop import LockstepLoop, RealtimeLoop, ReceivedCommand
from pmsm_control.nodes.motor_sim_params import (PlantScales, base_profile, build_config,
                                                 drive_specs, parameter_specs)
from pmsm_control.nodes.ros_msgs import (CLOCK_QOS, CLOCK_TOPIC, DIAGNOSTICS_QOS, OBSERVED_QOS,
                                         SETPOINT_QOS, ClockBytes, diag_name, drain,
                                         steady_timer)
from pmsm_control.nodes.ros_params import declare
from pmsm_control.nodes.true_state import (LOAD_TOPIC, RUN_UNTIL_TOPIC,  # noqa: F401
                                           TRUE_STATE_FIELDS, TRUE_STATE_TOPIC, pack_rows,
                                           unpack_rows)
from pmsm_control.realtime import set_thread_priority

DIAGNOSTICS_WINDOW = 1000     # periods the /diagnostics percentiles cover (1 s at 1 kHz)
REOPEN_BACKOFF_MIN = 0.1      # s before the first attempt to reopen a failed bus (doubling)
REOPEN_BACKOFF_MAX = 1.0      # s, the longest wait between attempts


class MotorSim(Node):
    """The simulated inverter: CAN side in a clock thread, rig topics in ROS."""

    def __init__(self):
        super().__init__('motor_sim')
        self._values = declare(self, parameter_specs())
        # the drive's values default to the profile's: what the node is given overrides
        base = base_profile(self._values)            # ConfigError: main() exits 2
        self._values.update(declare(self, drive_specs(base)))
        cfg = build_config(self._values, base)       # ConfigError: main() exits 2
        sim, settings, self._lockstep = cfg.sim, cfg.inverter, cfg.lockstep
        self.mode = sim.mode
        self.Ts = settings.Ts
        self._status_every = max(1, int(round(sim.status_period / self.Ts)))
        self._run_until = self._lockstep.run_until
        self._batch = sim.true_state_batch
        self._stats_file = sim.stats_file
        self._priority = sim.realtime_priority
        self.priority_error: str | None = None
        self.nominal, self.limits = load_motor_file(sim.motor_file or package_config('motor.yaml'))
        self._scales = cfg.plant
        try:
            self.protocol = DriveProtocol(sim.dbc_file or None, sim.node_id)
        except ProtocolError as exc:
            raise ConfigError('dbc_file', str(exc)) from None
        self.inverter = Inverter(self._true_motor(self._scales), self.limits, settings,
                                 cfg.drive)
        self.inverter.load_torque = sim.load_torque
        self.inverter.load_interlock = sim.load_interlock
        self.inverter.warm_up()       # numba before the clock starts, not in its first period
        self.count = dict(invalid_frames=0, other_frames=0, error_frames=0,
                          command_duplicate=0, command_stale=0, status_frames=0)
        self._counter = CounterTracker()
        self._invalid_event = False
        self._deferred_disable = False
        self._disable_tag = 0            # counter of the disable frame kept from a hold
        self._last_status: tuple | None = None
        self._last_status_k = -10**9
        self._last_sent_k = -1
        self._rows: list[tuple] = []
        self._lock = threading.Lock()
        self._gate = threading.Condition()
        self.stop = threading.Event()
        self.failure: str | None = None
        self._check_node_id(sim)                                     # before sending anything
        self._bus_args = (sim.interface, sim.channel, sim.bitrate)
        self.bus = open_bus(*self._bus_args)   # BusOpenError: a bad bus at start ends the node
        self._reopen_at = 0.0                  # monotonic time of the next reopen attempt
        self._backoff = REOPEN_BACKOFF_MIN
        self.count.update(bus_failures=0, bus_reopens=0, tx_dropped_bus_down=0)
        self.last_bus_error: str | None = None
        if self.mode == 'lockstep':
            self.loop = LockstepLoop(self.inverter, self._send, self._receive,
                                     self._lockstep.resend_timeout, self._lockstep.max_resends,
                                     on_period=self._record)
        else:
            # the batches go out in the period's idle slot, not at its deadline
            self.loop = RealtimeLoop(self.inverter, self._send, self._receive,
                                     on_period=self._record, on_idle=self._flush_full)
        self.true_pub = self.create_publisher(Float64MultiArray, TRUE_STATE_TOPIC, OBSERVED_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self.create_subscription(Float64, LOAD_TOPIC, self._on_load, SETPOINT_QOS)
        self.create_subscription(Float64, RUN_UNTIL_TOPIC, self._on_run_until, SETPOINT_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        steady_timer(self, 1.0, self._publish_diagnostics)
        self._clock_pub = None
        self._clock_k = -1
        # called with t_k [ns] where /clock is published, before it: the nodes composed
        # with this one take the simulated time from here (nodes/stack_clock.py)
        self.clock_listeners: list = []
        if self.mode == 'lockstep' and sim.publish_clock:
            from rosgraph_msgs.msg import Clock
            self._clock_bytes = ClockBytes(self.Ts)
            self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        self._t_start = math.nan      # monotonic time of the first period
        self._t_last = math.nan       # ... and of the end of the latest one
        self.thread = threading.Thread(target=self._run, name='inverter-clock', daemon=True)
        self.get_logger().info(
            f'{self.mode} inverter, Ts {self.Ts:g} s, drive {cfg.drive.name} '
            f'(seed {cfg.drive.seed}), on {sim.interface} {sim.channel}')

    def _check_node_id(self, sim) -> None:
        """ConfigError if another inverter already sends on this node's IDs: two axes
        with one node ID on one bus (their bridges could not tell the samples apart)."""
        if sim.node_id_check <= 0:
            return
        p = self.protocol
        heard = frames_heard(sim.interface, sim.channel, sim.bitrate,
                             {i: p.length(i) for i in (p.motion_id, p.current_id, p.status_id)},
                             sim.node_id_check)
        if heard:
            raise ConfigError('node_id', (
                f'{p.node_id}: another inverter already sends '
                f"{', '.join(f'0x{i:03X}' for i in sorted(heard))} on {sim.interface} "
                f'{sim.channel}; two axes on one bus need distinct node IDs (0..{p.max_node_id})'))

    def _true_motor(self, scales: PlantScales):
        f = scales.factors()
        L = f.pop('L', 1.0)
        motor = self.nominal.scaled(**f) if f else self.nominal
        return motor.scaled(L=L) if L != 1.0 else motor

    # -- CAN side (clock thread) --------------------------------------------------------
    def _bus_failed(self, exc: Exception) -> None:
        """The bus broke (a vanished python-can-remote server, an adapter gone): close it
        and keep the clock running, as an inverter whose bus is cut keeps its power stage
        and its watchdog; it is reopened with backoff (``_receive``)."""
        self.last_bus_error = f'{type(exc).__name__}: {exc}'
        self.count['bus_failures'] += 1
        close_bus(self.bus)
        self.bus = None
        self._backoff = REOPEN_BACKOFF_MIN
        self._reopen_at = time.monotonic() + self._backoff
        self.get_logger().warning(f'CAN bus down ({self.last_bus_error}); reopening')

    def _try_reopen(self) -> None:
        if time.monotonic() < self._reopen_at:
            return
        try:
            self.bus = open_bus(*self._bus_args)
        except BusOpenError:
            self._backoff = min(2.0 * self._backoff, REOPEN_BACKOFF_MAX)
            self._reopen_at = time.monotonic() + self._backoff
            return
        self.count['bus_reopens'] += 1
        self._last_status = None      # a DriveStatus at once for whoever listens now
        self.get_logger().info('CAN bus reopened')

    def _receive(self, timeout: float) -> ReceivedCommand | None:
        if self.bus is None:
            self._try_reopen()
            if self.bus is None:
                time.sleep(timeout)   # the wait is the clock's sleep: keep it
                return None
        try:
            msg = self.bus.recv(timeout)
        except Exception as exc:  # noqa: BLE001 - each backend raises its own types
            self._bus_failed(exc)
            return None
        arrival = time.monotonic()
        if msg is None:
            return None
        if msg.is_error_frame:
            self.count['error_frames'] += 1
            return None
        if msg.arbitration_id != self.protocol.command_id:
            self.count['other_frames'] += 1      # other nodes' traffic, not for the inverter
            return None
        try:
            cmd = self.protocol.decode(msg.arbitration_id, bytes(msg.data),
                                       is_extended_id=msg.is_extended_id,
                                       is_remote_frame=msg.is_remote_frame)
            self._counter.update(cmd.counter)
        except CounterError as exc:
            self.count[f'command_{exc.kind}'] += 1
            return None
        except ProtocolError:
            self.count['invalid_frames'] += 1
            self._invalid_event = True           # reported in the next DriveStatus
            return None
        return ReceivedCommand(cmd.answers, cmd.u_d, cmd.u_q, cmd.enable, arrival, cmd.counter)

    def _send(self, sample) -> None:
        k8 = sample.k % COUNTER_MODULO
        state, faults = sample.state, sample.faults
        if self._invalid_event:
            faults |= Fault.COMMAND_INVALID
        # A resend carries the status again: a bridge that joined late accepts no
        # sample before it has seen a DriveStatus.
        if (state, faults) != self._last_status or sample.k == self._last_sent_k or \
                sample.k - self._last_status_k >= self._status_every:
            self._send_status(k8, state, faults)
            self._last_status_k = sample.k
        self._last_sent_k = sample.k
        # applied: the counter of the command the plant ran on over [t_{k-1}, t_k)
        for frame in self.protocol.encode_sample(k8, sample.omega, sample.theta,
                                                 sample.i_d, sample.i_q,
                                                 self.inverter.applied % COUNTER_MODULO):
            self._send_frame(frame)

    def _send_frame(self, frame) -> None:
        if self.bus is None:
            self.count['tx_dropped_bus_down'] += 1
            return
        try:
            self.bus.send(to_message(frame))
        except Exception as exc:  # noqa: BLE001 - each backend raises its own types
            self._bus_failed(exc)

    def _send_status(self, k8: int, state: int, faults: int) -> None:
        self._send_frame(self.protocol.encode_status(k8, state, faults, self.limits.V_dc))
        self._last_status = (state, faults)
        self._invalid_event = False
        self.count['status_frames'] += 1

    def _gated(self) -> bool:
        return self._run_until >= 0.0 and self.inverter.k * self.Ts >= self._run_until

    def _hold(self) -> None:
        """Hold point (the clock stands still): publish what we have, keep reading.

        A disable received while held acts at once in real time. In lockstep the
        simulated time stands still, while the bridge's watchdogs count wall time
        and send disable frames during a long hold; such a disable is kept and acts
        at the start of the next period (before that period's answer, so an
        answering enable overrides it) or when motor_sim stops, not on the sample
        the controller is about to see.
        """
        self._flush()
        while self._gated() and not self.stop.is_set():
            cmd = self._receive(0.02)
            if cmd is None or cmd.enable:
                continue
            self._disable_tag = cmd.counter
            if self.mode == 'lockstep':
                self._deferred_disable = True
            elif self.inverter.state != DriveState.DISABLED:
                self._apply_disable_now()
        if self._deferred_disable and not self.stop.is_set():
            self._deferred_disable = False
            # at the update where the next answer acts (that period's start, or the next
            # one's with apply_at next_period), queued first, so that the answer wins
            latch = self.Ts if self.inverter.settings.apply_at == 'next_period' else 0.0
            self.inverter.command(0.0, 0.0, False, at=latch, tag=self._disable_tag)

    def _apply_disable_now(self) -> None:
        self.inverter.command_now(0.0, 0.0, False, tag=self._disable_tag)
        s = self.inverter.sample()
        self._send_status(s.k % COUNTER_MODULO, s.state, s.faults)

    def _run(self) -> None:
        self.priority_error = set_thread_priority(self._priority)
        if self.priority_error:
            self.get_logger().warning(f'realtime_priority: {self.priority_error}')
        try:
            started = False
            while not self.stop.is_set():
                if self._clock_pub is not None and self.inverter.k != self._clock_k:
                    # the simulation is at t_k: the clock first, then whatever happens at t_k
                    self._clock_k = self.inverter.k
                    for listener in self.clock_listeners:
                        listener(self._clock_k * self._clock_bytes.period_ns)
                    self._clock_pub.publish(self._clock_bytes(self._clock_k))
                if self._gated():
                    self._hold()
                    started = False            # real time: a new deadline grid after a hold
                    continue
                if not started:
                    if math.isnan(self._t_start):
                        self._t_start = time.monotonic()
                    if self.mode == 'realtime':
                        self.loop.start()
                    started = True
                if not self.loop.period(self.stop.is_set):   # rows: on_period
                    break
        except Exception as exc:  # noqa: BLE001 - an error in the clock ends the node, with the reason
            self.failure = f'{type(exc).__name__}: {exc}'
        finally:
            self.stop.set()

    def _record(self, s) -> None:
        self._t_last = time.monotonic()
        inv = self.inverter
        row = (s.k, s.t, s.omega, s.theta, s.i_d, s.i_q, inv.u_applied[0], inv.u_applied[1],
               inv.load_applied, int(s.state), int(s.faults))
        if self._batch:
            with self._lock:
                self._rows.append(row)
                n = len(self._rows)
            # real time: in the idle slot (_flush_full); at the deadline only where
            # no command has come for 4 batches' worth of periods
            if n >= (self._batch if self.mode == 'lockstep' else 4 * self._batch):
                self._flush()

    def _flush_full(self) -> None:
        """The batch, if full (RealtimeLoop's idle slot, on the clock thread)."""
        if len(self._rows) >= self._batch > 0:
            self._flush()

    def _flush(self) -> None:
        with self._lock:
            rows, self._rows = self._rows, []
        if rows:
            self.true_pub.publish(pack_rows(rows))

    # -- ROS side (executor thread) -----------------------------------------------------
    def _on_load(self, msg: Float64) -> None:
        if not math.isfinite(msg.data):
            self.get_logger().warning(f'{LOAD_TOPIC} {msg.data!r} rejected (not finite)')
            return
        self.inverter.load_torque = float(msg.data)

    def _on_run_until(self, msg: Float64) -> None:
        if not math.isfinite(msg.data):
            self.get_logger().warning(f'{RUN_UNTIL_TOPIC} {msg.data!r} rejected (not finite)')
            return
        self._run_until = float(msg.data)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Live parameters (load_torque, plant.*, lockstep.run_until, the drive's
        magnitudes; the others are read-only): the whole set validated, then applied
        (a drive change at the start of the next period)."""
        params = [p for p in params if p.name in self._values]
        values = dict(self._values)
        values.update((p.name, p.value) for p in params)
        try:
            cfg = build_config(values)
            motor = self._true_motor(cfg.plant)
            motor.validate('plant')
            drive_changed = cfg.drive.values() != self.inverter.drive.values()
            if drive_changed:
                self.inverter.request_drive(cfg.drive)
        except (ConfigError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        changed = {p.name for p in params}
        self._values = values
        if 'load_torque' in changed:
            self.inverter.load_torque = cfg.sim.load_torque
        if 'lockstep.run_until' in changed:
            self._run_until = cfg.lockstep.run_until
        if cfg.plant != self._scales:
            self._scales = cfg.plant
            self.inverter.set_motor(motor)
            self.get_logger().info(f'true plant now {motor}')
        if drive_changed:
            self.get_logger().info(f'drive now {cfg.drive.name}: {cfg.drive.values()}')
        return SetParametersResult(successful=True)

    def figures(self, window: int | None = None) -> dict:
        """The run's figures (stats_file: the whole run; diagnostics: percentiles over
        the last ``window`` periods, so that the 1 Hz report costs the same after an
        hour as after a second: it runs under the GIL beside the real-time clock)."""
        loop, inv = self.loop, self.inverter
        recent = loop.latencies[-window:] if window else loop.latencies
        lat = np.asarray(recent) if recent else np.array([math.nan])
        lat_p50, lat_p99 = np.percentile(lat, [50, 99])     # one partition for both
        wall = self._t_last - self._t_start     # NaN before the first period
        out = dict(mode=self.mode, drive=inv.drive.name, drive_seed=inv.drive.seed,
                   k=inv.k, t=inv.t, periods=loop.periods, wall_s=wall,
                   periods_per_s=loop.periods / wall if wall > 0 else math.nan,  # NaN > 0 is False
                   state=inv.state.name, faults=fault_names(inv.faults), trips=inv.trips,
                   commands=inv.commands, stale_answers=loop.stale,
                   latch_misses=inv.latch_misses,
                   latency_n=len(loop.latencies),
                   latency_p50_s=float(lat_p50), latency_p99_s=float(lat_p99),
                   latency_max_s=float(np.max(lat)), **self.count,
                   command_counter_resyncs=self._counter.resyncs, failure=self.failure,
                   bus_open=self.bus is not None, last_bus_error=self.last_bus_error,
                   realtime_priority=self._priority, priority_error=self.priority_error)
        if isinstance(loop, RealtimeLoop):
            recent = loop.lateness[-window:] if window else loop.lateness
            late = np.asarray(recent) if recent else np.array([math.nan])
            late_p50, late_p99 = np.percentile(late, [50, 99])
            sent = loop.send_lateness[-window:] if window else loop.send_lateness
            sent = np.asarray(sent) if sent else np.array([math.nan])
            out.update(missed=loop.missed, too_old_commands=loop.too_old,
                       lateness_p50_s=float(late_p50),
                       lateness_p99_s=float(late_p99),
                       lateness_max_s=float(np.max(late)),
                       # deadline -> feedback on the bus (the wake-up, the period's
                       # integration and the send)
                       send_lateness_p99_s=float(np.percentile(sent, 99)),
                       send_lateness_max_s=float(np.max(sent)))
            if window is None and recent:
                # when the worst wake-up happened: wake-ups before it x Ts, so a lower
                # bound of the time since the start (missed periods are not counted)
                out['lateness_max_after_s'] = float(np.argmax(late) * self.Ts)
        else:
            out.update(resends=loop.resends, unanswered=loop.unanswered)
        return out

    def _publish_diagnostics(self) -> None:
        f = self.figures(window=DIAGNOSTICS_WINDOW)
        level = DiagnosticStatus.OK
        if f['state'] == 'FAULT' or f['failure']:
            level = DiagnosticStatus.ERROR
        elif f.get('missed') or f.get('unanswered'):
            level = DiagnosticStatus.WARN
        msg = f"{f['state']}" + (f" ({','.join(f['faults'])})" if f['faults'] else '')
        status = DiagnosticStatus(level=level, name=f'{diag_name(self)}: inverter',
                                  hardware_id=diag_name(self),
                                  message=msg, values=[KeyValue(key=k, value=_fmt(x))
                                                       for k, x in f.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def write_stats(self) -> None:
        if self._stats_file:
            Path(self._stats_file).write_text(json.dumps(self.figures(), indent=1) + '\n')

    # -- start and stop (main() and the drive_stack container) -------------------------
    @property
    def disabled(self) -> bool:
        """The power stage is off, or a disable it received is about to act (pending in
        the period being served, or kept from a hold)."""
        inv = self.inverter
        return inv.state != DriveState.ENABLED or inv.disable_pending or self._deferred_disable

    @property
    def publishes_clock(self) -> bool:
        """Whether this node publishes /clock (lockstep with ``publish_clock``)."""
        return self._clock_pub is not None

    def start(self) -> None:
        """Start the inverter clock (the node's own thread)."""
        self.thread.start()

    def finish(self) -> None:
        """Stop the clock, then send what is left while the ROS context is still alive:
        a disable that came during the last hold, the last rows, the diagnostics and
        the stats file; close the bus."""
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join(5.0)
        if (self._deferred_disable or self.inverter.disable_pending) and \
                not self.thread.is_alive():
            try:
                # a disable that came during the last hold, or in the period being served
                self._apply_disable_now()
            except Exception:  # noqa: BLE001 - the bus is gone: the state still counts
                pass
        self._flush()
        self._publish_diagnostics()
        self.write_stats()
        close_bus(self.bus)


def _fmt(x) -> str:
    if isinstance(x, float):
        return f'{x:.6g}'
    if isinstance(x, list):
        return ','.join(x)
    return str(x)


def main(args=None) -> int:
    # Own SIGINT/SIGTERM handling: the clock stops first, then the last rows and
    # the stats go out while the ROS context is still alive.
    from pmsm_control.nodes.stacks import dump_stacks_on_signal
    dump_stacks_on_signal()            # kill -USR1: every thread's stack to stderr
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = MotorSim()
    except (ConfigError, ParameterException, BusOpenError, ValueError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return EXIT_BAD_INPUT
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: node.stop.set())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    node.start()
    try:
        while not node.stop.is_set():
            executor.spin_once(timeout_sec=0.05)
    finally:
        node.finish()
        drain([node], 2.0)             # observers get every row before the node goes
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    if node.failure:
        print(f'error: motor_sim stopped: {node.failure}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())

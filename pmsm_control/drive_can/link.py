"""The bridge's CAN side without ROS: bus ownership, reception, watchdogs, transmission.

``DriveLink`` owns one python-can bus and two threads:

- the reader thread blocks in ``bus.recv``, decodes every frame, pairs the two
  feedback frames of one inverter sample (SampleAssembler), checks the rolling
  counter (CounterTracker) and hands each complete sample to ``on_sample`` right
  there, in the reader thread, so that a sample reaches ROS without waiting for an
  executor; it also reopens the bus with exponential backoff after a failure
  (receive/send error, bus-off error frame, remote server gone);
- the watchdog thread holds the drive disabled (a disable frame at once, then one
  every ``command_timeout``) whenever commands must not reach it: the bridge is not
  forwarding (lifecycle inactive), no valid command came within
  ``command_timeout``, no feedback came within ``feedback_timeout`` (the
  controller would be flying blind), the drive was disabled by ``disable()`` or a
  drive FAULT is latched. It does not depend on the ROS executor.

The drive's gate (the bridge's ~/enable, ~/disable, ~/clear_faults services):
``disable()`` holds the drive disabled until ``enable()``; a DriveStatus in state
FAULT latches the fault at the bridge, and the drive is held disabled until
``clear_faults()``, which refuses while a cause the bridge can see persists (no
feedback, no commands from the controller for a command timeout, current flowing
with the power stage off). While held, each valid command is answered with a
disable frame for the same sample (``answers`` = that sample): the inverter keeps
getting one answer per sample, disabled, and the controller is not cut off. The
watchdog's own disable frames carry the counter of the sample answered last, never
that of a sample still waiting for its answer, so that a lockstep inverter
(model/sim_loop.py) can take a disable answering its sample as that sample's answer.

Commands go out from the caller's thread (``command``), serialized with the
watchdog's disable frames by one lock that also owns the command counter.
Everything that happens is counted (``counters``) and summarized for
/diagnostics by ``health()``.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import can

from pmsm_control.config_errors import ConfigError
from pmsm_control.drive_can import bus as canbus
from pmsm_control.node_params import param_range
from pmsm_control.realtime import MAX_PRIORITY, set_thread_priority
from pmsm_control.drive_can.counters import CounterError, CounterTracker, counter_delta
from pmsm_control.drive_can.pairing import SampleAssembler
from pmsm_control.drive_can.protocol import (Command, Current, DriveProtocol, FrameLengthError,
                                             Motion, Sample, SignalRangeError, Status,
                                             UnknownFrameError)
from pmsm_control.drive_interface import COUNTER_MODULO, DriveState, Fault, fault_names

OK, WARN, ERROR = 0, 1, 2          # diagnostic_msgs/DiagnosticStatus levels
_RX_POLL = 0.05                    # s, reader wakes at least this often to see stop()
_LATENCY_WINDOW = 1000             # latencies kept for the percentiles (1 s at 1 kHz)
_RING = 1024                       # reception times kept, indexed by seq


@dataclass(frozen=True)
class LinkConfig:
    """The link's settings; drive_bridge's parameters of the same names (node_params)."""

    interface: str = 'socketcan'  # python-can interface: socketcan, virtual, remote, ...
    channel: str = 'vcan0'  # can0/vcan0 (socketcan), ws://127.0.0.1:PORT/ (remote)
    bitrate: int = field(default=1_000_000, metadata=param_range(10_000, 1_000_000, 1))  # [bit/s] (socketcan: set by `ip link`, only checked here)
    # Up to 60 s: a lockstep simulation may hold a sample for long (slow controller,
    # debugger); on an inverter the defaults (ms) are what protects the machine.
    command_timeout: float = field(default=0.01, metadata=param_range(0.001, 60.0))  # [s] without a valid /drive/command before the drive is held disabled
    feedback_timeout: float = field(default=0.02, metadata=param_range(0.001, 60.0))  # [s] without an inverter sample before the bridge reports a fault and holds the drive disabled
    reconnect_backoff_min: float = field(default=0.1, metadata=param_range(0.01, 10.0))  # [s] before the first attempt to reopen a failed bus
    reconnect_backoff_max: float = field(default=2.0, metadata=param_range(0.01, 60.0))  # [s] longest wait between reopen attempts (doubles)
    realtime_priority: int = field(default=0, metadata=param_range(0, MAX_PRIORITY, 1))  # SCHED_FIFO priority of the CAN reader thread, which also runs the composed controller, and of the watchdog thread (1..99, needs root or CAP_SYS_NICE; refused: a warning); 0: normal scheduling
    # With the power stage off the currents decay to zero within a fraction of a
    # millisecond; a current that stays means the cause of an overcurrent persists.
    clear_faults_max_current: float = field(default=1.0, metadata=param_range(0.0, 1.0e3))  # [A] ~/clear_faults refuses to reset an overcurrent while the measured |i_dq| is above this

    def validate(self, prefix: str = '') -> None:
        """The checks between fields (each field's range is its spec's)."""
        if self.reconnect_backoff_max < self.reconnect_backoff_min:
            raise ConfigError(f'{prefix}reconnect_backoff_max', 'must be >= reconnect_backoff_min')
        try:
            # A missing SocketCAN interface may appear later (adapter plugged in): it is
            # reported on /diagnostics and retried, not a configuration error.
            canbus.check_bus_parameters(self.interface, self.channel, self.bitrate,
                                        check_exists=False)
        except canbus.BusOpenError as exc:
            raise ConfigError(f'{prefix}interface/channel/bitrate', str(exc)) from None


COUNTER_NAMES = (
    'rx_frames', 'tx_frames', 'samples', 'lost_samples', 'unknown_id', 'other_node_frames',
    'bad_length',
    'duplicate_counter', 'stale_counter', 'resent_samples', 'unpaired_frames',
    'counter_resyncs',
    'samples_before_status', 'foreign_commands', 'error_frames', 'bus_failures',
    'bus_reopens', 'tx_errors', 'tx_dropped_bus_down', 'commands', 'commands_dropped',
    'disable_frames', 'command_timeouts', 'feedback_timeouts', 'commands_saturated',
    'commands_held', 'faults_latched')


class DriveLink:
    """See the module docstring. ``on_sample(seq, sample, status, t_rx)``; ``on_change()``
    is called (from either thread) when the health summary changes level or message."""

    def __init__(self, config: LinkConfig, protocol: DriveProtocol,
                 on_sample: Callable[[int, Sample, Status, float], None],
                 on_change: Callable[[], None] = lambda: None,
                 clock: Callable[[], float] = time.monotonic):
        canbus.check_bus_parameters(config.interface, config.channel, config.bitrate,
                                    check_exists=False)   # a missing interface: retried
        self.config = config
        self.proto = protocol
        # Looked up once, not per command (the DBC does not change under a link).
        self._u_range = (protocol.signal_range('DriveCommand', 'u_d'),
                         protocol.signal_range('DriveCommand', 'u_q'))
        self._on_sample = on_sample
        self._on_change = on_change
        self._clock = clock
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        self._bus: can.BusABC | None = None
        self._tx_lock = threading.Lock()
        self._tx_counter = 0
        # command counter -> seq of the sample that frame answered (-1: a disable frame
        # or never sent): the inverter's ``applied`` counter, mapped back
        self._tx_answers = [-1] * COUNTER_MODULO
        self._tx_failed: str | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._assembler = SampleAssembler()
        self._tracker = CounterTracker(resends=True)   # seq = counter (mod 256)
        self._status_rejects = 0
        self.status: Status | None = None
        self.last_error = ''
        self.bus_down_reason = 'not opened yet'
        now = clock()
        self._started = now
        self._last_feedback = now
        self._last_command = now
        self._last_disable = -1e9
        self.forwarding = False
        self.feedback_timed_out = False
        self.command_timed_out = False
        self.user_enabled = True             # enable() / disable()
        # After a command timeout, a lost bus and the controller's own enable 0,
        # enabling commands wait for a DISABLED DriveStatus: the inverter has taken the disable (DISABLED), or it had faulted
        # first (FAULT, latched below). Forwarding at once would make that disable and
        # the next enable the 0 -> 1 edge that clears an inverter FAULT the bridge has
        # not heard of yet (a status still in flight).
        self.confirm_disabled = False
        self.fault_latched: Fault | None = None   # a drive FAULT, until clear_faults()
        # after clear_faults(): (-1, 0) until an enabling command went out, then its seq
        # and send time; a FAULT status before that command took effect is the old
        # fault on its way out (see _accept_status)
        self._clearing: tuple[int, float] | None = None
        self.last_sample: Sample | None = None
        self._last_seq_sent = -1
        self._published_seq = -1
        # seq -> (seq, inverter counter, reception time) of the last _RING samples: the
        # command's ``answers`` is the inverter's own counter of the sample (equal to
        # seq mod 256, CounterTracker(resends=True); taken from here all the same).
        self._rx = [(-1, 0, 0.0)] * _RING
        self.latencies: deque[float] = deque(maxlen=_LATENCY_WINDOW)
        self._health = (OK, '')
        self.priority_error: str | None = None   # why realtime_priority was not applied
        self._reader_ready = threading.Event()

    # ---- life cycle -----------------------------------------------------------------
    def start(self) -> None:
        """Try to open the bus now (failures are retried), start both threads."""
        self._try_open()
        for target, name in ((self._reader, 'can-reader'), (self._watchdog, 'can-watchdog')):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        self._reader_ready.wait(2.0)          # priority_error is known from here on

    def stop(self) -> None:
        """Send a disable frame (if the bus is up), stop the threads, close the bus."""
        self.forwarding = False
        self.send_disable()
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(2.0)
        with self._tx_lock:
            canbus.close_bus(self._bus)
            self._bus = None
        self.bus_down_reason = 'closed'

    @property
    def bus_open(self) -> bool:
        return self._bus is not None

    def set_forwarding(self, on: bool) -> None:
        """Lifecycle active (commands reach the drive) or not (drive held disabled)."""
        self._last_command = self._clock()    # a fresh command_timeout from now
        self.command_timed_out = False
        self.forwarding = on
        if not on:
            self.send_disable()
        self._notify()

    # ---- transmission ---------------------------------------------------------------
    def _send(self, encode: Callable[[int], tuple[int, bytes]], answers_seq: int = -1) -> bool:
        """One command frame with the next counter; ``answers_seq``: the sample seq it
        answers (-1: the bridge's own disable frame, which answers none), kept by
        counter so that the inverter's ``applied`` report maps back to it
        (``applied_seq``). A disable frame that answers a sample maps back too: the
        controller then sees the link's lag while the gates are off."""
        with self._tx_lock:
            bus = self._bus
            if bus is None:
                self.counters['tx_dropped_bus_down'] += 1
                return False
            msg = canbus.to_message(encode(self._tx_counter))
            # before the send: the inverter may report the frame before send() returns
            self._tx_answers[self._tx_counter] = answers_seq
            try:
                bus.send(msg, timeout=0.01)
            except Exception as exc:  # noqa: BLE001 - any backend failure means: bus down
                self.counters['tx_errors'] += 1
                self._tx_failed = f'send failed: {exc or type(exc).__name__}'
                return False
            self._tx_counter = (self._tx_counter + 1) % COUNTER_MODULO
            self.counters['tx_frames'] += 1
            return True

    def _answered_counter(self) -> int:
        """The inverter counter a disable frame of our own carries: that of the sample
        answered last, else one before the newest sample (nothing answered yet), so that
        it never stands for the answer to a sample still waiting for one."""
        k = self._last_seq_sent
        if k >= 0 and self._rx[k % _RING][0] == k:
            return self._rx[k % _RING][1]
        if self._published_seq >= 0:
            return (self._rx[self._published_seq % _RING][1] - 1) % COUNTER_MODULO
        return COUNTER_MODULO - 1

    def send_disable(self) -> bool:
        """One disable frame (enable 0, zero voltage)."""
        self._last_disable = self._clock()
        answers = self._answered_counter()
        ok = self._send(lambda k: self.proto.disable_command(k, answers))
        if ok:
            self.counters['disable_frames'] += 1
        return ok

    # ---- the drive's gate (drive_bridge's services) ---------------------------------
    @property
    def held(self) -> bool:
        """Commands are answered with disable frames (disabled, or a fault latched)."""
        return not self.user_enabled or self.fault_latched is not None or \
            self.confirm_disabled

    def _cannot_reach(self) -> str | None:
        if self._bus is None:
            return f'CAN bus down: {self.bus_down_reason}'
        if self.feedback_timed_out or self.status is None:
            return (f'no feedback from the drive for more than '
                    f'{self.config.feedback_timeout * 1e3:g} ms')
        return None

    def enable(self) -> tuple[bool, str]:
        """Let the controller's commands reach the drive again; (done, message)."""
        if not self.forwarding:
            return False, 'the bridge is not active: activate it first (lifecycle)'
        why = self._cannot_reach()
        if why is not None:
            return False, f'{why}: not enabled'
        if self.fault_latched is not None:
            return False, (f'drive FAULT latched ({_names(self.fault_latched)}): '
                           'call ~/clear_faults first')
        if self.user_enabled:
            return True, 'already enabled'
        self.user_enabled = True
        self._notify()
        return True, "enabled: the controller's commands reach the drive"

    def disable(self) -> tuple[bool, str]:
        """Hold the drive disabled until enable(); (done, message)."""
        was = self.user_enabled
        self.user_enabled = False
        sent = self.send_disable()
        self._notify()
        if not sent:
            return False, (f'CAN bus down: {self.bus_down_reason}: no disable frame could be '
                           'sent (the drive stays held disabled when the bus is back; its own '
                           'watchdog disables it meanwhile)')
        return True, ('disabled: the drive is held disabled until ~/enable' if was else
                      'already disabled: disable frame sent again')

    def clear_faults(self) -> tuple[bool, str]:
        """Reset a latched drive fault unless a cause the bridge can see persists;
        (done, message). The disable frame sent now is the 0 of the 0 -> 1 edge that
        clears the inverter's latch (DBC); the controller's next enabling command is
        the 1."""
        why = self._cannot_reach()
        if why is not None:
            return False, f'{why}: cannot tell whether the cause persists; not cleared'
        st = self.status
        drive_fault = st.state == DriveState.FAULT
        if self.fault_latched is None and not drive_fault:
            return True, 'no fault latched: nothing to clear'
        faults = Fault((self.fault_latched or 0) | (st.faults if drive_fault else 0))
        causes = []
        if Fault.COMMAND_TIMEOUT in faults and (not self.forwarding or self.command_timed_out
                                                or self._last_seq_sent < 0):
            causes.append(f'command_timeout: no valid /drive/command for more than '
                          f'{self.config.command_timeout * 1e3:g} ms (is the controller '
                          'running, the bridge active?)')
        s = self.last_sample
        if Fault.OVERCURRENT in faults and s is not None:
            i = math.hypot(s.i_d, s.i_q)
            if i > self.config.clear_faults_max_current:
                causes.append(f'overcurrent: |i_dq| = {i:.2f} A with the power stage off '
                              f'(above clear_faults_max_current '
                              f'{self.config.clear_faults_max_current:g} A)')
        if causes:
            return False, 'not cleared, the cause persists: ' + '; '.join(causes)
        self.fault_latched = None
        self._clearing = (-1, 0.0)
        self.send_disable()
        self.confirm_disabled = False        # asked for: the next enable is the 1 of the edge
        self._notify()
        return True, (f'{_names(faults)} cleared at the bridge: the drive leaves FAULT at the '
                      "controller's next enabling command (the 0 -> 1 edge; a cause the "
                      'inverter still sees trips it again)')

    def command(self, seq: float, u_d: float, u_q: float, enable: bool) -> str | None:
        """Forward one /drive/command; returns None if sent, else why it was dropped."""
        reason = self._check_command(seq)
        if reason is None and self.held:
            return self._answer_disabled(int(seq))
        if reason is None:
            k = int(seq)
            rx = self._rx[k % _RING]       # (seq, inverter counter, reception time)
            answers = rx[1]
            try:
                # The one check of the voltage: the codec refuses NaN/inf (and clamps
                # a finite value to the DBC's range, counted below).
                sent = self._send(lambda k: self.proto.encode_command(
                    k, answers, u_d, u_q, enable, clamp=True), k)
            except SignalRangeError as exc:
                reason = str(exc)
            else:
                if not sent:
                    reason = 'bus down'
                (d_lo, d_hi), (q_lo, q_hi) = self._u_range
                if not (d_lo <= u_d <= d_hi and q_lo <= u_q <= q_hi):
                    self.counters['commands_saturated'] += 1
        if reason is not None:
            self.counters['commands_dropped'] += 1
            return reason
        now = self._clock()
        self.counters['commands'] += 1
        if not enable:
            self.confirm_disabled = True     # the controller's own disable: the same wait
        if enable and self._clearing is not None and self._clearing[0] < 0:
            self._clearing = (k, now)
        self._last_seq_sent = k
        self._last_command = now
        if self.command_timed_out:
            self.command_timed_out = False
            self._notify()
        self.latencies.append(now - rx[2])
        return None

    def _answer_disabled(self, k: int) -> str | None:
        """A valid command while held: a disable frame answering the same sample."""
        answers = self._rx[k % _RING][1]
        if not self._send(lambda c: self.proto.disable_command(c, answers), k):
            self.counters['commands_dropped'] += 1
            return 'bus down'
        self.counters['commands_held'] += 1
        self.counters['disable_frames'] += 1
        self._last_seq_sent = k
        self._last_command = self._clock()      # the controller is alive
        if self.command_timed_out:
            self.command_timed_out = False
            self._notify()
        return None

    def _check_command(self, seq: float) -> str | None:
        # Every reason names the command's seq, so that /diagnostics tells which
        # command a drop was about.
        if not math.isfinite(seq) or not float(seq).is_integer():
            return f'seq {seq!r} is not an integer'
        if not self.forwarding:
            return f'seq {int(seq)}: bridge not active'
        if self.feedback_timed_out:
            return f'seq {int(seq)}: no feedback from the drive'
        seq = int(seq)
        if seq <= self._last_seq_sent:
            return f'seq {seq} already answered (last {self._last_seq_sent})'
        if seq > self._published_seq:
            return f'seq {seq} answers no published sample (newest {self._published_seq})'
        if self._rx[seq % _RING][0] != seq:
            return f'seq {seq} is too old (more than {_RING} samples)'
        return None

    def applied_seq(self, counter: int, seq: int) -> int:
        """The seq answered by the command frame with ``counter`` that the inverter
        reports applied at sample ``seq``; -1 if none: the bridge's own disable frame
        (one that answers no sample), a counter this link never sent, or one that
        cannot have acted then (not older than ``seq``, or more than half the counter
        range behind it: another epoch of the counter)."""
        a = self._tx_answers[counter % COUNTER_MODULO]
        if a < 0 or not 0 < seq - a < COUNTER_MODULO // 2:
            return -1
        return a

    # ---- reception ------------------------------------------------------------------
    def _try_open(self) -> bool:
        try:
            bus = canbus.open_bus(self.config.interface, self.config.channel,
                                  self.config.bitrate)
        except canbus.BusOpenError as exc:
            self.last_error = str(exc)
            self.bus_down_reason = str(exc)
            return False
        with self._tx_lock:
            self._bus = bus
            self._tx_failed = None
        self.bus_down_reason = ''
        return True

    def _fail(self, reason: str) -> None:
        """The bus is unusable: close it; the reader reopens it with backoff."""
        with self._tx_lock:
            canbus.close_bus(self._bus)
            self._bus = None
        self.counters['bus_failures'] += 1
        self.confirm_disabled = True         # the inverter's watchdog may trip meanwhile
        self.last_error = self.bus_down_reason = reason
        self._assembler.reset()
        self._notify()

    def _reader(self) -> None:
        self.priority_error = set_thread_priority(self.config.realtime_priority)
        self._reader_ready.set()
        backoff = self.config.reconnect_backoff_min
        while not self._stop.is_set():
            if self._bus is None:
                if self._stop.wait(backoff):
                    return
                if self._try_open():
                    self.counters['bus_reopens'] += 1
                    backoff = self.config.reconnect_backoff_min
                    self._notify()
                else:
                    backoff = min(2.0 * backoff, self.config.reconnect_backoff_max)
                continue
            if self._tx_failed:
                self._fail(self._tx_failed)
                continue
            try:
                msg = self._bus.recv(_RX_POLL)
            except Exception as exc:  # noqa: BLE001 - remote server gone, socket error, ...
                if not self._stop.is_set():
                    self._fail(f'receive failed: {exc or type(exc).__name__}')
                continue
            if msg is not None:
                self._handle(msg)

    def _handle(self, msg: can.Message) -> None:
        c = self.counters
        c['rx_frames'] += 1
        if msg.is_error_frame:
            c['error_frames'] += 1
            text, bus_off = canbus.describe_error_frame(msg)
            self.last_error = f'error frame: {text}'
            if bus_off:
                self._fail('bus-off')
            return
        try:
            frame = self.proto.decode(msg.arbitration_id, msg.data,
                                      is_extended_id=msg.is_extended_id,
                                      is_remote_frame=msg.is_remote_frame)
        except UnknownFrameError:
            if self.proto.other_node(msg.arbitration_id) is not None and \
                    not msg.is_extended_id:
                c['other_node_frames'] += 1      # another axis on this bus
            else:
                c['unknown_id'] += 1
            return
        except FrameLengthError:
            c['bad_length'] += 1
            return
        if isinstance(frame, (Motion, Current)):
            before = self._assembler.unpaired
            sample = self._assembler.add(frame)
            c['unpaired_frames'] += self._assembler.unpaired - before
            if sample is not None:
                self._accept_sample(sample)
        elif isinstance(frame, Status):
            self._accept_status(frame)
        elif isinstance(frame, Command):
            c['foreign_commands'] += 1     # another controller on this bus

    def _accept_status(self, status: Status) -> None:
        # The status counter is the sample counter when it was taken: it may repeat
        # (two changes within one sample) but must not go back, except after the
        # inverter restarted (a few rejects in a row, as in CounterTracker).
        prev = self.status
        if prev is not None and counter_delta(status.counter, prev.counter) < 0:
            self._status_rejects += 1
            if self._status_rejects < self._tracker.resync_after:
                self.counters['stale_counter'] += 1
                return
        self._status_rejects = 0
        self.status = status
        if status.state == DriveState.FAULT and self.fault_latched is None:
            # held disabled until clear_faults(): a faulted drive is not re-enabled by
            # the controller's next command. Right after a clear, FAULT is the old fault
            # until the enabling command that clears it has reached the inverter: a
            # status taken after that command's sample, once a command_timeout has
            # passed since it went out (the inverter's answer to it may lag by periods).
            # A clear that a hold overtook before any enabling command carried it out
            # (a lost bus, a command timeout or the controller's own enable 0 since:
            # confirm_disabled, a wait for a DISABLED status that a faulted drive never
            # sends) is abandoned: the FAULT latches again and asks for a new clear,
            # instead of a drive held in FAULT that the bridge reports unlatched.
            c = self._clearing
            if c is None or (c[0] < 0 and self.confirm_disabled) or (
                    c[0] >= 0 and
                    counter_delta(status.counter, self._rx[c[0] % _RING][1]) > 0
                    and self._clock() - c[1] >= self.config.command_timeout):
                self.fault_latched = Fault(status.faults)
                self._clearing = None
                self.counters['faults_latched'] += 1
                self._notify()
        elif status.state != DriveState.FAULT:
            self._clearing = None
        # DISABLED: the drive took the disable. A FAULT is latched above (held by the
        # latch) or, right after clear_faults, the old one on its way out: neither
        # ends the wait, so that no disable-enable edge clears a fault unasked.
        if self.confirm_disabled and status.state == DriveState.DISABLED:
            self.confirm_disabled = False
        if prev is None or (prev.state, prev.faults) != (status.state, status.faults):
            self._notify()

    def _accept_sample(self, sample: Sample) -> None:
        c = self.counters
        resyncs = self._tracker.resyncs
        try:
            seq = self._tracker.update(sample.counter)
        except CounterError as err:
            self.counters[f'{err.kind}_counter'] += 1
            return
        c['counter_resyncs'] += self._tracker.resyncs - resyncs
        c['lost_samples'] += self._tracker.gap
        # A resend (same counter again, e.g. lockstep motor_sim got no answer) is the
        # same sample: published again with the same seq, so that the controller's
        # duplicate check drops it if it answered already, and a command still
        # answers the inverter's counter of that sample.
        c['resent_samples'] += self._tracker.resent
        if self.status is None:
            c['samples_before_status'] += 1   # state/u_dc unknown: not a full snapshot
            return
        t_rx = self._clock()
        self._last_feedback = t_rx
        if self.feedback_timed_out:
            self.feedback_timed_out = False
            self._notify()
        self._rx[seq % _RING] = (seq, sample.counter, t_rx)
        self._published_seq = seq
        self.last_sample = sample
        c['samples'] += 1
        self._on_sample(seq, sample, self.status, t_rx)

    # ---- watchdogs ------------------------------------------------------------------
    def _watchdog(self) -> None:
        # the second half of the bridge's safety: as urgent as the reader (a starved
        # watchdog disabled a lost controller's drive 10 ms late under load, soak)
        set_thread_priority(self.config.realtime_priority)
        cfg = self.config
        # at most 1 ms: a lost controller is disabled within command_timeout + 1 ms
        period = min(max(min(cfg.command_timeout, cfg.feedback_timeout) / 4.0, 0.0005), 0.001)
        while not self._stop.wait(period):
            self.check_watchdogs()

    def check_watchdogs(self) -> None:
        """One watchdog pass (the watchdog thread calls it every timeout/4, at most 1 ms)."""
        cfg = self.config
        now = self._clock()
        if not self.feedback_timed_out and now - self._last_feedback > cfg.feedback_timeout:
            self.feedback_timed_out = True
            self.counters['feedback_timeouts'] += 1
            self._tracker.reset()        # the next sample starts a new counter epoch
            self._assembler.reset()
            self._notify()
        if self.forwarding and not self.command_timed_out and \
                now - self._last_command > cfg.command_timeout:
            self.command_timed_out = True
            # the inverter may have run on without commands (its feedback late or
            # lost too) and its own watchdog tripped: hear that before enabling
            self.confirm_disabled = True
            self.counters['command_timeouts'] += 1
            self._notify()
        hold = not self.forwarding or self.command_timed_out or self.feedback_timed_out \
            or self.held
        if hold and now - self._last_disable >= cfg.command_timeout:
            self.send_disable()
        self._notify_if_changed()

    # ---- diagnostics ----------------------------------------------------------------
    def health(self) -> tuple[int, str]:
        """(level, message) of the bridge: the worst condition first."""
        if self._bus is None:
            return ERROR, f'CAN bus down: {self.bus_down_reason}'
        if self.feedback_timed_out:
            return ERROR, (f'feedback timeout: no sample from the drive for more than '
                           f'{self.config.feedback_timeout * 1e3:g} ms; drive held disabled')
        st = self.status
        if self.fault_latched is not None or (st is not None and st.state == DriveState.FAULT):
            faults = self.fault_latched if self.fault_latched is not None else st.faults
            return ERROR, (f'drive FAULT: {_names(faults)}; held disabled until '
                           '~/clear_faults')
        if not self.user_enabled:
            return WARN, 'disabled by ~/disable: drive held disabled until ~/enable'
        if self.command_timed_out:
            return WARN, (f'command timeout: no /drive/command for more than '
                          f'{self.config.command_timeout * 1e3:g} ms; drive held disabled')
        if self.counters['foreign_commands']:
            return WARN, 'another node sends DriveCommand frames on this bus'
        if not self.forwarding:
            return OK, 'inactive: drive held disabled'
        return OK, f'running, drive {_state_name(st.state) if st else "state unknown"}'

    def _notify(self) -> None:
        self._notify_if_changed(force=True)

    def _notify_if_changed(self, force: bool = False) -> None:
        h = self.health()
        if force or h != self._health:
            self._health = h
            self._on_change()

    def latency_percentiles(self) -> tuple[float, float, float] | None:
        """(p50, p99, max) [s] of sample reception -> command frame sent, or None."""
        lat = sorted(self.latencies)
        if not lat:
            return None
        n = len(lat)
        return lat[n // 2], lat[min(n - 1, int(0.99 * n))], lat[-1]


def _names(faults: int) -> str:
    return ', '.join(fault_names(faults)) or 'no fault bits'


def _state_name(state: int) -> str:
    return state.name if isinstance(state, DriveState) else f'unknown state {state}'

"""ROS side of the loop-message layout (drive_interface.py) and the QoS of every topic.

The layout itself lives in ``pmsm_control.drive_interface`` (no ROS import); this
module is the one place that turns it into ``std_msgs/Float64MultiArray`` and back,
and the one place that states the QoS of each topic (DESIGN.md, "Topics"). Every
node (speed_controller, drive_bridge, motor_sim, recorder) imports it, so keep it
small and stable.

Why the loop QoS is reliable, keep-last 1, volatile (``LOOP_QOS``):
- keep-last 1: a control loop wants the *newest* sample, never a queue of old
  ones. If the reader falls behind, the older sample is overwritten, not delivered
  late; the receiver sees a seq gap and counts it.
- reliable: on this middleware (Fast DDS, shared memory/loopback) best-effort depth 1
  lost 0.4-2.6 % of samples at 1 kHz (docs/platform.md). Reliable with depth 1 only
  ever repairs the latest sample and never blocks the writer (its history is one
  sample deep), so it costs no queueing delay.
- volatile: a controller (re)starting must not be handed a sample from the past, and
  a bridge must not apply an old command to the inverter.

The *publishers* of the loop topics use ``LOOP_PUBLISHER_QOS``: the same, but a
writer history of ``OBSERVER_HISTORY`` = 10 000 samples (10 s at 1 kHz). What a subscriber is handed is set
by its own depth (the controller's and the bridge's stay 1: the newest sample, no
queue); the writer's depth only decides how far an observer may fall behind before
a sample is lost to it. With depth 1 on the writer a recorder that lagged by two
samples (a lockstep loop running at 1300 periods/s beside it) lost 4 % of
/drive/state, and with 1000 a recorder behind a lockstep loop that runs several
thousand periods/s (drive_stack) lost a third of /speed in a 1.6 s run: the lockstep
loop may outrun its observers by as many samples as the history holds. Keep-last
never blocks the writer, so the deeper history costs the loop nothing. The operator
topics' publishers keep as many (``OBSERVED_QOS``); an observer that wants to stay
current rather than complete subscribes with a smaller depth (``OPERATOR_QOS``:
1000), so that it never falls further behind than that.
"""
from __future__ import annotations

import math
import struct
import time
from typing import NamedTuple

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from pmsm_control.drive_interface import (COMMAND_FIELDS, COMMAND_LABEL, NO_FAULT, STATE_FIELDS,
                                          STATE_LABEL, DriveCommand, DriveFeedback,
                                          split_status_word, status_word)


def _qos(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


LOOP_QOS = _qos(1)          # /drive/state, /drive/command subscriptions (module docstring)
#: samples an observer (recorder, closed_loop driver) may fall behind a loop publisher
OBSERVER_HISTORY = 10_000
LOOP_PUBLISHER_QOS = _qos(OBSERVER_HISTORY)  # ... and their publishers (module docstring)
SETPOINT_QOS = _qos(10)     # /speed_ref, /load_torque: a user's few messages must all arrive
OPERATOR_QOS = _qos(1000)   # operator topics' subscribers: up to 1000 unread samples each
#: the publishers of /speed, /iq, /id, /d1_hat and the true state: observers may lag
OBSERVED_QOS = _qos(OBSERVER_HISTORY)
DIAGNOSTICS_QOS = _qos(10)  # /diagnostics: rclpy's default profile, stated explicitly
#: /clock, absolute by convention. Reliable and deep like the loop publishers, so that a
#: recorder behind a lockstep loop gets every tick (rclpy's own time source subscribes
#: best effort, keep last 1, and is matched all the same)
CLOCK_TOPIC = '/clock'
CLOCK_QOS = _qos(OBSERVER_HISTORY)


class LayoutError(ValueError):
    """A Float64MultiArray that does not carry the expected layout."""


class StateValues(NamedTuple):
    """The values of one /drive/state message as they travel (all float64; fields and
    units: drive_interface.py). The loop itself reads a typed DriveFeedback."""

    seq: float
    stamp: float
    omega: float
    theta: float
    i_d: float
    i_q: float
    u_dc: float
    status: float
    applied: float = -1.0


class CommandValues(NamedTuple):
    """The values of one /drive/command message as they travel (all float64). The loop
    itself writes a typed DriveCommand."""

    seq: float
    stamp: float
    u_d: float
    u_q: float
    enable: float


assert StateValues._fields == STATE_FIELDS and CommandValues._fields == COMMAND_FIELDS


def diag_name(node) -> str:
    """The node's full name without the leading slash (``axis0/drive_bridge``): the
    prefix of its /diagnostics status names, which several axes share."""
    return node.get_fully_qualified_name().lstrip('/')


def _pack(label: str, values, out: Float64MultiArray | None) -> Float64MultiArray:
    if out is None:
        out = Float64MultiArray()
        out.layout.dim = [MultiArrayDimension(label=label, size=len(values), stride=len(values))]
    elif not out.layout.dim or out.layout.dim[0].label != label:
        raise LayoutError(f'message to reuse has layout {out.layout.dim!r}, expected {label!r}')
    out.data = [float(v) for v in values]
    return out


def _unpack(msg: Float64MultiArray, label: str, n: int, what: str) -> list[float]:
    dims = msg.layout.dim
    got = dims[0].label if dims else '<no layout>'
    if got != label:
        raise LayoutError(f'{what}: layout label {got!r}, expected {label!r}')
    if len(msg.data) != n:
        raise LayoutError(f'{what}: {len(msg.data)} values, expected {n}')
    return msg.data.tolist()


def pack_state(state: StateValues | tuple,
               out: Float64MultiArray | None = None) -> Float64MultiArray:
    """/drive/state message from StateValues (or a tuple in STATE_FIELDS order).

    ``out``: a message made by an earlier pack_state to refill (saves building the
    layout on every sample; publish() serialises at once, so reuse is safe).
    """
    if len(state) != len(STATE_FIELDS):
        raise LayoutError(f'state: {len(state)} values, expected {len(STATE_FIELDS)}')
    return _pack(STATE_LABEL, state, out)


def unpack_state(msg: Float64MultiArray) -> StateValues:
    """StateValues from a /drive/state message; LayoutError if the layout differs."""
    return StateValues(*_unpack(msg, STATE_LABEL, len(STATE_FIELDS), 'state'))


def pack_command(command: CommandValues | tuple,
                 out: Float64MultiArray | None = None) -> Float64MultiArray:
    """/drive/command message from CommandValues (or a tuple in COMMAND_FIELDS order).

    ``out``: as for pack_state.
    """
    if len(command) != len(COMMAND_FIELDS):
        raise LayoutError(f'command: {len(command)} values, expected {len(COMMAND_FIELDS)}')
    return _pack(COMMAND_LABEL, command, out)


def unpack_command(msg: Float64MultiArray) -> CommandValues:
    """CommandValues from a /drive/command message; LayoutError if the layout differs."""
    return CommandValues(*_unpack(msg, COMMAND_LABEL, len(COMMAND_FIELDS), 'command'))


# ---- typed records <-> messages (the loop's DriveFeedback and DriveCommand) ------------
def _seq(value: float, what: str) -> int:
    if not (math.isfinite(value) and float(value).is_integer()):
        raise LayoutError(f'{what}: seq {value!r} is not an integer')
    return int(value)


def state_values(fb: DriveFeedback) -> tuple:
    """The float64 values of the /drive/state message of ``fb`` (status word packed;
    an unknown state is sent as state 15, which names none)."""
    state = 0xF if fb.state is None else fb.state
    return (float(fb.seq), fb.stamp, fb.omega, fb.theta, fb.i_d, fb.i_q, fb.u_dc,
            float(status_word(state, fb.faults)), float(fb.applied))


def feedback_from_state(msg: Float64MultiArray) -> DriveFeedback:
    """DriveFeedback of a /drive/state message; LayoutError if the layout differs or
    seq is not an integer. A non-finite status word is state None, no faults."""
    seq, stamp, omega, theta, i_d, i_q, u_dc, status, applied = \
        _unpack(msg, STATE_LABEL, len(STATE_FIELDS), 'state')
    state, faults = split_status_word(status) if math.isfinite(status) else (None, NO_FAULT)
    # applied: an integer seq, else unknown (-1)
    applied = int(applied) if math.isfinite(applied) and float(applied).is_integer() else -1
    return DriveFeedback(_seq(seq, 'state'), stamp, omega, theta, i_d, i_q, u_dc, state, faults,
                         applied)


def command_values(cmd: DriveCommand) -> tuple:
    """The float64 values of the /drive/command message of ``cmd``."""
    return float(cmd.seq), cmd.stamp, cmd.u_d, cmd.u_q, 1.0 if cmd.enable else 0.0


def command_msg(cmd: DriveCommand) -> Float64MultiArray:
    """The /drive/command message of ``cmd``."""
    return pack_command(command_values(cmd))


def state_msg(fb: DriveFeedback) -> Float64MultiArray:
    """The /drive/state message of ``fb``."""
    return pack_state(state_values(fb))


def command_from_msg(msg: Float64MultiArray) -> DriveCommand:
    """DriveCommand of a /drive/command message; LayoutError if the layout differs, seq
    is not an integer or enable is neither 0.0 nor 1.0. The voltages are checked
    where they are encoded for the drive (drive_can/link.py), once."""
    seq, stamp, u_d, u_q, enable = _unpack(msg, COMMAND_LABEL, len(COMMAND_FIELDS), 'command')
    if enable not in (0.0, 1.0):
        raise LayoutError(f'command: enable must be 0.0 or 1.0, got {enable!r}')
    return DriveCommand(_seq(seq, 'command'), stamp, u_d, u_q, enable == 1.0)


class Serialized:
    """Serialized (CDR, little endian) messages of one fixed layout, built without a
    message object.

    Observers of the loop get their messages from the loop thread; ``publish(bytes)``
    skips rclpy's conversion of a Python message. The bytes are the CDR encoding of
    ``template`` with its float64 values (the last field of each type used here)
    replaced; alignment padding is zero (rclpy's own serializer leaves whatever was
    in memory there, which a reader ignores). Checked once against rclpy's
    deserializer.
    """

    def __init__(self, prefix: bytes, n: int, msg_type):
        from rclpy.serialization import deserialize_message

        self._prefix = prefix
        self._pack = struct.Struct(f'<{n}d').pack
        probe = self(*[float(i + 1) for i in range(n)])
        got = deserialize_message(probe, msg_type)
        if _values(got, n) != [float(i + 1) for i in range(n)]:
            raise LayoutError(f'{msg_type.__name__}: unexpected serialization')

    def __call__(self, *values: float) -> bytes:
        return self._prefix + self._pack(*values)


def _values(msg, n: int) -> list[float]:
    return [msg.data] if n == 1 else list(msg.data)


_CDR_LE = b'\x00\x01\x00\x00'      # encapsulation: CDR, little endian


def _array_prefix(label: str, n: int) -> bytes:
    """Float64MultiArray with one dimension ``label`` (size = stride = n), up to its data."""
    body = bytearray(struct.pack('<I', 1))                 # layout.dim: one element
    text = label.encode() + b'\0'
    body += struct.pack('<I', len(text)) + text            # dim[0].label
    body += bytes(-len(body) % 4)
    body += struct.pack('<III', n, n, 0)                   # size, stride, data_offset
    body += struct.pack('<I', n)                           # data: n float64
    body += bytes(-len(body) % 8)
    return _CDR_LE + bytes(body)


def state_serializer() -> Serialized:
    """/drive/state as bytes: ``s(*state_values(fb))``."""
    n = len(STATE_FIELDS)
    return Serialized(_array_prefix(STATE_LABEL, n), n, Float64MultiArray)


def command_serializer() -> Serialized:
    """/drive/command as bytes: ``s(*command_values(cmd))``."""
    n = len(COMMAND_FIELDS)
    return Serialized(_array_prefix(COMMAND_LABEL, n), n, Float64MultiArray)


def float64_serializer() -> Serialized:
    """std_msgs/Float64 as bytes: ``s(value)``."""
    return Serialized(_CDR_LE, 1, Float64)


class ClockBytes:
    """rosgraph_msgs/Clock as CDR bytes for simulated time k Ts, exact in integer ns."""

    def __init__(self, period: float):
        from rclpy.serialization import deserialize_message

        self.period_ns = int(round(period * 1e9))
        self._pack = struct.Struct('<iI').pack
        got = deserialize_message(self(3, ), Clock).clock
        if (got.sec, got.nanosec) != divmod(3 * self.period_ns, 1_000_000_000):
            raise LayoutError('rosgraph_msgs/Clock: unexpected serialization')

    def __call__(self, k: int) -> bytes:
        return _CDR_LE + self._pack(*divmod(k * self.period_ns, 1_000_000_000))


class JointStateBytes:
    """sensor_msgs/JointState of one joint as CDR bytes (speed_controller's
    /joint_states, control/joint_state.py): ``j(stamp_ns, position, velocity, effort)``.
    Checked once against rclpy's deserializer."""

    def __init__(self, name: str, frame_id: str = ''):
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState

        body = bytearray(8)                                   # header.stamp

        def text(value: str) -> None:
            body.extend(bytes(-len(body) % 4))
            raw = value.encode() + b'\0'
            body.extend(struct.pack('<I', len(raw)) + raw)
        text(frame_id)                                        # header.frame_id
        body.extend(bytes(-len(body) % 4) + struct.pack('<I', 1))
        text(name)                                            # name: [name]
        self._at = []
        for _ in range(3):                                    # position, velocity, effort
            body.extend(bytes(-len(body) % 4) + struct.pack('<I', 1))
            body.extend(bytes(-len(body) % 8))
            self._at.append(4 + len(body))
            body.extend(bytes(8))
        self._template = _CDR_LE + bytes(body)
        got = deserialize_message(self(3_000_000_007, 1.0, 2.0, 3.0), JointState)
        if (got.header.stamp.sec, got.header.stamp.nanosec, list(got.name), got.header.frame_id,
                list(got.position), list(got.velocity), list(got.effort)) != \
                (3, 7, [name], frame_id, [1.0], [2.0], [3.0]):
            raise LayoutError('sensor_msgs/JointState: unexpected serialization')

    def __call__(self, stamp_ns: int, position: float, velocity: float,
                 effort: float) -> bytes:
        b = bytearray(self._template)
        struct.pack_into('<iI', b, 4, *divmod(int(stamp_ns), 1_000_000_000))
        p, v, e = self._at
        struct.pack_into('<d', b, p, position)
        struct.pack_into('<d', b, v, velocity)
        struct.pack_into('<d', b, e, effort)
        return bytes(b)


def clock_ns(data: bytes) -> int:
    """Time [ns] of a serialized rosgraph_msgs/Clock (the recorder's raw subscription)."""
    sec, nsec = struct.unpack_from('<iI', data, 4)
    return sec * 1_000_000_000 + nsec


def steady_timer(node, period: float, callback):
    """A timer on the steady clock. ``create_timer`` ticks on the node's clock, which
    under use_sim_time is the simulated one: a lockstep run that holds (or has not
    published /clock yet) would stop diagnostics and graph polling, which are about the
    process, not the simulation."""
    from rclpy.clock import Clock as RosClock, ClockType
    return node.create_timer(period, callback, clock=RosClock(clock_type=ClockType.STEADY_TIME))


def drain(nodes, timeout: float = 5.0) -> bool:
    """Wait until every reliable reader has acknowledged everything the nodes published
    (at most ``timeout`` s in all); True if they all did. Called at shutdown, before a
    node's publishers go away: a lockstep loop runs ahead of its observers (a recorder
    may be a few thousand samples behind at the end of a run), and what a publisher
    had not delivered when its process ends is lost to them."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    done = True
    for node in nodes:
        for pub in list(node.publishers):
            left = deadline - time.monotonic()
            try:
                done = pub.wait_for_all_acked(Duration(seconds=max(left, 0.0))) and done
            except Exception:  # noqa: BLE001 - a publisher already destroyed: nothing to wait for
                pass
    return done


def node_time(clock) -> float:
    """A node's time [s]: ROS time where use_sim_time is on, else the system clock.

    Clock.now() builds a Time object (~6 us); without sim time the ROS clock *is*
    the system clock, so the loop path reads that directly.
    """
    if clock.ros_time_is_active:
        return clock.now().nanoseconds * 1e-9
    return time.time_ns() * 1e-9

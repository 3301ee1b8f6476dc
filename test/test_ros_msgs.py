"""pack/unpack of the loop messages and the layout-label check (no ROS graph needed)."""
import math

import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pmsm_control.drive_interface import COMMAND_LABEL, STATE_LABEL
from pmsm_control.nodes import ros_msgs
from pmsm_control.nodes.ros_msgs import (CommandValues, LayoutError, pack_command,
                                         StateValues, pack_state, unpack_command, unpack_state)


def test_state_round_trip_keeps_every_field_and_label():
    s = StateValues(seq=2.0**52, stamp=1.5, omega=-62.8, theta=3.1, i_d=0.1, i_q=-2.5,
                   u_dc=311.0, status=5.0)
    msg = pack_state(s)
    assert msg.layout.dim[0].label == STATE_LABEL
    assert unpack_state(msg) == s


def test_command_round_trip():
    c = CommandValues(seq=7.0, stamp=0.25, u_d=-1.0, u_q=math.pi, enable=1.0)
    msg = pack_command(c)
    assert msg.layout.dim[0].label == COMMAND_LABEL
    assert unpack_command(msg) == c


def test_wrong_label_is_rejected_naming_both_layouts():
    msg = pack_command(CommandValues(1, 0, 0, 0, 1))
    with pytest.raises(LayoutError, match='expected .seq,stamp,omega'):
        unpack_state(msg)


def test_missing_layout_and_wrong_length_are_rejected():
    msg = Float64MultiArray()
    msg.data = [0.0] * 9
    with pytest.raises(LayoutError, match='no layout'):
        unpack_state(msg)
    msg.layout.dim = [MultiArrayDimension(label=STATE_LABEL, size=8, stride=8)]
    msg.data = [0.0] * 8
    with pytest.raises(LayoutError, match='8 values, expected 9'):
        unpack_state(msg)
    with pytest.raises(LayoutError, match='expected 5'):
        pack_command((1.0, 2.0))


def test_loop_qos_is_reliable_keep_last_one_volatile():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    q = ros_msgs.LOOP_QOS
    assert (q.reliability, q.history, q.depth, q.durability) == (
        ReliabilityPolicy.RELIABLE, HistoryPolicy.KEEP_LAST, 1, DurabilityPolicy.VOLATILE)
    assert ros_msgs.SETPOINT_QOS.depth == 10 and ros_msgs.OPERATOR_QOS.depth == 1000 and ros_msgs.OBSERVED_QOS.depth == 10_000
    # the loop's publishers: the same policies, a history an observer may lag behind in
    p = ros_msgs.LOOP_PUBLISHER_QOS
    assert (p.reliability, p.history, p.depth, p.durability) == (
        ReliabilityPolicy.RELIABLE, HistoryPolicy.KEEP_LAST, 10_000, DurabilityPolicy.VOLATILE)


def test_reused_message_is_refilled_and_checked():
    msg = pack_command(CommandValues(1, 0, 0, 0, 1))
    again = pack_command(CommandValues(2, 0.5, 1.0, -1.0, 0), msg)
    assert again is msg and unpack_command(msg) == CommandValues(2, 0.5, 1.0, -1.0, 0)
    with pytest.raises(LayoutError, match='reuse'):
        pack_state(StateValues(*[0.0] * 8), msg)


def test_typed_feedback_and_command_round_trip_through_the_messages():
    from pmsm_control.drive_interface import DriveCommand, DriveFeedback, DriveState, Fault
    fb = DriveFeedback(2**40, 1.5, -62.8, 3.1, 0.1, -2.5, 311.0, DriveState.FAULT,
                       Fault.OVERCURRENT | Fault.COMMAND_TIMEOUT, 2**40 - 2)
    back = ros_msgs.feedback_from_state(ros_msgs.state_msg(fb))
    assert back == fb and type(back.seq) is int and back.state is DriveState.FAULT
    assert type(back.applied) is int and back.applied == 2**40 - 2
    # the applied command is optional: none known (-1), also from a non-integer value
    assert ros_msgs.feedback_from_state(ros_msgs.state_msg(fb._replace(applied=-1))).applied == -1
    bad = pack_state(StateValues(3, 0, 0, 0, 0, 0, 0, 1, math.nan))
    assert ros_msgs.feedback_from_state(bad).applied == -1
    cmd = DriveCommand(7, 0.25, -1.0, math.pi, True)
    assert ros_msgs.command_from_msg(ros_msgs.command_msg(cmd)) == cmd
    assert ros_msgs.command_msg(cmd._replace(enable=False)).data[4] == 0.0


def test_typed_conversion_rejects_what_the_loop_cannot_take():
    with pytest.raises(LayoutError, match='seq nan is not an integer'):
        ros_msgs.feedback_from_state(pack_state(StateValues(math.nan, 0, 0, 0, 0, 0, 0, 1)))
    with pytest.raises(LayoutError, match='seq 1.5 is not an integer'):
        ros_msgs.command_from_msg(pack_command(CommandValues(1.5, 0, 0, 0, 1)))
    with pytest.raises(LayoutError, match='enable must be 0.0 or 1.0'):
        ros_msgs.command_from_msg(pack_command(CommandValues(1, 0, 0, 0, 0.5)))
    # a status word that names no state (or is not finite): state None, the loop decides
    fb = ros_msgs.feedback_from_state(pack_state(StateValues(3, 0, 0, 0, 0, 0, 0, math.nan)))
    assert fb.state is None and fb.faults == 0


def test_serialized_messages_are_what_rclpy_reads_back():
    """What the observers get without a message object is the message: rclpy's
    deserializer reads it back, and it has the length of rclpy's serialization."""
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64

    from pmsm_control.drive_interface import DriveCommand, DriveFeedback, DriveState, Fault
    fb = DriveFeedback(12345, 0.5, 62.8, 6.2, -0.25, 3.5, 311.0, DriveState.ENABLED,
                       Fault.INTERNAL)
    raw = ros_msgs.state_serializer()(*ros_msgs.state_values(fb))
    msg = deserialize_message(raw, Float64MultiArray)
    assert msg.layout.dim[0].label == STATE_LABEL and ros_msgs.feedback_from_state(msg) == fb
    assert len(raw) == len(serialize_message(ros_msgs.state_msg(fb)))
    cmd = DriveCommand(12345, 0.75, 1.0, -2.0, True)
    raw = ros_msgs.command_serializer()(*ros_msgs.command_values(cmd))
    assert ros_msgs.command_from_msg(deserialize_message(raw, Float64MultiArray)) == cmd
    assert len(raw) == len(serialize_message(ros_msgs.command_msg(cmd)))
    for v in (0.0, -1.25, math.inf):
        raw = ros_msgs.float64_serializer()(v)
        assert deserialize_message(raw, Float64).data == v and raw == serialize_message(Float64(data=v))


def test_observed_batch_fills_takes_and_round_trips():
    from pmsm_control.nodes.observed import OBSERVED_FIELDS, ObservedBatch, unpack_observed
    b = ObservedBatch(3)
    f = len(OBSERVED_FIELDS)
    assert b.take() is None
    assert b.add(*range(f)) is None and b.add(*range(f, 2 * f)) is None
    msg = b.add(*range(2 * f, 3 * f))
    rows = unpack_observed(msg)
    assert rows.shape == (3, f) and rows.ravel().tolist() == list(range(3 * f))
    assert b.take() is None                     # the full batch went with the message
    b.add(*[1.5] * f)
    assert unpack_observed(b.take()).shape == (1, f)


def test_observed_layout_is_checked():
    from pmsm_control.nodes.observed import ObservedBatch, unpack_observed
    from pmsm_control.nodes.true_state import pack_rows
    with pytest.raises(ValueError, match='observed: unexpected layout'):
        unpack_observed(pack_rows([]))          # another table's label
    b = ObservedBatch(1)
    msg = b.add(*[0.0] * 9)
    msg.data = msg.data[:-1]                    # one value short
    with pytest.raises(ValueError, match='unexpected layout'):
        unpack_observed(msg)

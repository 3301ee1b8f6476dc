"""NodeSpinner: a callback that raises is reported and counted, and the node goes on
receiving (the soak's operator once went deaf for the rest of a run when its spinner
thread ended on one)."""
from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.usefixtures('ros')


def test_a_raising_callback_does_not_stop_the_spinner(capfd):
    import rclpy
    from std_msgs.msg import Float64

    from pmsm_control.bringup.spinner import NodeSpinner
    from pmsm_control.nodes.ros_msgs import SETPOINT_QOS

    got = []

    def on_msg(msg):
        got.append(msg.data)
        if msg.data == 1.0:
            raise ValueError('bad value 1.0')

    sub_node = rclpy.create_node('spinner_under_test')
    sub_node.create_subscription(Float64, 'spinner_test', on_msg, SETPOINT_QOS)
    spinner = NodeSpinner(sub_node)
    pub_node = rclpy.create_node('spinner_test_publisher')
    pub = pub_node.create_publisher(Float64, 'spinner_test', SETPOINT_QOS)
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        for v in (0.0, 1.0, 2.0, 1.0, 3.0):
            pub.publish(Float64(data=v))
            time.sleep(0.05)
        while len(got) < 5 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got == [0.0, 1.0, 2.0, 1.0, 3.0]          # the messages after the error too
        assert spinner.errors == {'ValueError: bad value 1.0': 2}
        assert spinner.thread.is_alive()
        err = capfd.readouterr().err
        assert err.count('error: in a callback of node spinner_under_test') == 1, err
        assert 'Traceback' in err and 'bad value 1.0' in err
    finally:
        spinner.close()
        pub_node.destroy_node()

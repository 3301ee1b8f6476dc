"""speed_controller's ~/observed: every sample it answered, in batches of rows.

/speed, /iq, /id and /d1_hat carry one std_msgs/Float64 per sample: easy to plot, but
at 1 kHz each is a write per millisecond to every subscriber, and a subscriber in
another process makes each write cost the loop thread (Fast DDS sends on the calling
thread with the GIL held; docs/drive_stack.md "Where the loop's tail comes from").
~/observed carries the same values with the sample's seq, ``observed_batch`` rows per
std_msgs/Float64MultiArray (one write per 50 ms at the defaults), row-major, the
layout labelled like motor_sim's true_state.
"""
from __future__ import annotations

from array import array

from std_msgs.msg import Float64MultiArray

from pmsm_control.nodes.true_state import pack_table, unpack_table

#: relative to the namespace, for an observer node: /axis0/speed_controller/observed
OBSERVED_TOPIC = 'speed_controller/observed'
#: seq and stamp of the drive sample (unwrapped seq; s), the shaped reference w (rad/s),
#: the measured speed (rad/s) and currents (A), the disturbance estimate d1_hat (rad/s²),
#: the voltage command that answered it (V)
OBSERVED_FIELDS = ('seq', 'stamp', 'reference', 'omega', 'i_d', 'i_q', 'd1_hat', 'u_d', 'u_q')


class ObservedBatch:
    """Rows of OBSERVED_FIELDS collected on the loop thread, ``size`` per message."""

    def __init__(self, size: int):
        self.size = int(size)
        self._data = array('d')

    def add(self, *row: float) -> Float64MultiArray | None:
        """One sample's row; the message when the batch is full, else None."""
        self._data.extend(row)
        if len(self._data) >= self.size * len(OBSERVED_FIELDS):
            return self.take()
        return None

    def take(self) -> Float64MultiArray | None:
        """The rows collected so far as a message (None if there are none)."""
        if not self._data:
            return None
        data, self._data = self._data, array('d')
        return pack_table(data, OBSERVED_FIELDS)


def unpack_observed(msg: Float64MultiArray):
    """rows x OBSERVED_FIELDS (numpy); ValueError if the layout is not OBSERVED_FIELDS."""
    return unpack_table(msg, OBSERVED_FIELDS, OBSERVED_TOPIC)

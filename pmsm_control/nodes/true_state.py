"""motor_sim's test-rig topics: their names, and /motor_sim/true_state as a message.

/motor_sim/true_state carries rows of ``model.sim_loop.ROW_FIELDS`` (the plant's true
state per period, the voltage and load applied over it), ``true_state_batch`` rows
per std_msgs/Float64MultiArray; the closed_loop driver builds its trace from them.
"""
from __future__ import annotations

from array import array

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pmsm_control.model.sim_loop import ROW_FIELDS

# Relative names, the same for motor_sim and for an observer node beside it (a private
# ~/true_state would resolve under the observer's own name): in namespace /axis0 they
# are /axis0/motor_sim/true_state, /axis0/motor_sim/run_until, /axis0/load_torque.
TRUE_STATE_TOPIC = 'motor_sim/true_state'
RUN_UNTIL_TOPIC = 'motor_sim/run_until'
LOAD_TOPIC = 'load_torque'
#: one row per period of /motor_sim/true_state (model/sim_loop.py)
TRUE_STATE_FIELDS = ROW_FIELDS
TRUE_STATE_LABEL = ','.join(TRUE_STATE_FIELDS)


def pack_table(data, fields: tuple[str, ...]) -> Float64MultiArray:
    """Rows x ``fields`` as one Float64MultiArray, row-major; ``data``: a flat sequence
    of floats (array('d'), list) or rows; the column dimension is labelled with the
    fields, so a reader can tell one table from another."""
    f = len(fields)
    flat = np.asarray(data, dtype=np.float64).ravel()
    n = len(flat) // f
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='rows', size=n, stride=n * f),
                      MultiArrayDimension(label=','.join(fields), size=f, stride=f)]
    # array('d'): rclpy takes its buffer as it is (a list would be converted float by
    # float, on the loop thread for ~/observed and on the inverter clock for true_state)
    msg.data = array('d', flat.tobytes())
    return msg


def unpack_table(msg: Float64MultiArray, fields: tuple[str, ...], topic: str) -> np.ndarray:
    """Inverse of pack_table; ValueError if the layout is not ``fields``."""
    dims = msg.layout.dim
    if len(dims) != 2 or dims[1].label != ','.join(fields) or \
            len(msg.data) != dims[0].size * dims[1].size:
        raise ValueError(f'{topic}: unexpected layout')
    return np.asarray(msg.data, dtype=np.float64).reshape(dims[0].size, dims[1].size)


def pack_rows(rows: list[tuple]) -> Float64MultiArray:
    """/motor_sim/true_state: rows x TRUE_STATE_FIELDS, row-major."""
    return pack_table(rows, TRUE_STATE_FIELDS)


def unpack_rows(msg: Float64MultiArray) -> np.ndarray:
    """Inverse of pack_rows; ValueError if the layout is not TRUE_STATE_FIELDS."""
    return unpack_table(msg, TRUE_STATE_FIELDS, TRUE_STATE_TOPIC)

"""The loop's interface: drive states and faults, the status word, the typed drive
state and command, and the layout of the two loop messages. No ROS import.

The control loop (control/speed_loop.py) reads one ``DriveFeedback`` per inverter
sample and writes one ``DriveCommand``, in the spirit of ros2_control's read ->
update -> write. The same two records travel as messages where a loop runs between
processes (or is watched by a recorder): the layouts below.

Drive states and faults are the inverter's (config/pmsm_drive.dbc, DriveStatus):
``DriveState`` and ``Fault`` are the one definition that the CAN protocol, the
simulated inverter, the bridge and the controller share; ``status_word`` packs them
into the ``status`` field of /drive/state.

Both are ``std_msgs/msg/Float64MultiArray`` (common_interfaces only; this package
has no interface package). ``layout.dim[0].label`` carries the comma-separated
field names below, so a reader can check it is talking to the same layout
version; ``data`` carries the values in this order. Sequence numbers are exact in
float64 up to 2**53.

State (drive_bridge -> speed_controller, topic ``/drive/state``), one per
inverter sample, a consistent snapshot:
    seq    inverter sample counter, unwrapped (loss/reordering detection)
    stamp  sample time [s] (ROS time at reception; simulated time in lockstep)
    omega  mechanical rotor speed [rad/s]
    theta  mechanical rotor angle [rad], in [0, 2 pi)
    i_d    d-axis current [A]
    i_q    q-axis current [A]
    u_dc   DC-link voltage [V]
    status status word: DriveState in bits 0-3, Fault bits in bits 4-11
    applied seq of the state sample answered by the command the plant ran on over the
           period that ended at this sample (the inverter's report, DriveFeedbackCurrent
           ``applied``, mapped back by the bridge); -1: none known (gates off, a disable
           frame, no report, or a command the bridge did not send)

Command (speed_controller -> drive_bridge, topic ``/drive/command``):
    seq     seq of the state sample this command answers
    stamp   time the command was computed [s]
    u_d     d-axis voltage [V]
    u_q     q-axis voltage [V]
    enable  1.0 to run the power stage, 0.0 to disable it
"""
from __future__ import annotations

from enum import IntEnum, IntFlag
from typing import NamedTuple

#: the inverter's sample counter (and every rolling counter of the DBC) is 8 bits
COUNTER_MODULO = 256


class DriveState(IntEnum):
    """State of the inverter's power stage (DriveStatus.state)."""

    DISABLED = 0     # gates off, waiting for an enabling command
    ENABLED = 1      # gates on, the commanded voltage is applied
    FAULT = 2        # gates off, latched until a disable/enable cycle


class Fault(IntFlag):
    """Fault bits of DriveStatus: bit i is signal ``fault_<name>`` of the DBC."""

    OVERCURRENT = 1 << 0
    OVERVOLTAGE = 1 << 1
    UNDERVOLTAGE = 1 << 2
    OVERTEMPERATURE = 1 << 3
    POSITION_SENSOR = 1 << 4
    COMMAND_TIMEOUT = 1 << 5
    COMMAND_INVALID = 1 << 6
    INTERNAL = 1 << 7


NO_FAULT = Fault(0)
#: the DBC's fault signal suffixes, bit order
FAULT_NAMES = tuple(f.name.lower() for f in Fault)


def fault_names(faults: int) -> list[str]:
    """Names of the fault bits set in ``faults``, bit order."""
    return [name for i, name in enumerate(FAULT_NAMES) if faults >> i & 1]


def status_word(state: int, faults: int) -> int:
    """The ``status`` field of /drive/state: state in bits 0-3, faults in bits 4-11."""
    return (int(state) & 0xF) | ((int(faults) & 0xFF) << 4)


def split_status_word(word: int) -> tuple[DriveState | None, Fault]:
    """Inverse of status_word: (state, faults); state None if the word names none."""
    word = int(word)
    try:
        state = DriveState(word & 0xF)
    except ValueError:
        state = None
    return state, Fault((word >> 4) & 0xFF)


class DriveFeedback(NamedTuple):
    """One inverter sample as the loop reads it (typed /drive/state, SI units)."""

    seq: int            # inverter sample counter, unwrapped
    stamp: float        # sample time [s]
    omega: float        # mechanical rotor speed [rad/s]
    theta: float        # mechanical rotor angle [rad]
    i_d: float          # [A]
    i_q: float          # [A]
    u_dc: float         # DC-link voltage [V]
    state: DriveState | None   # None: the status word named no state
    faults: Fault
    applied: int = -1   # seq answered by the command applied over [t_{k-1}, t_k); -1: unknown


class DriveCommand(NamedTuple):
    """One command as the loop writes it (typed /drive/command, SI units)."""

    seq: int            # seq of the feedback sample it answers
    stamp: float        # time it was computed [s]
    u_d: float          # [V]
    u_q: float          # [V]
    enable: bool        # run the power stage


STATE_FIELDS = ('seq', 'stamp', 'omega', 'theta', 'i_d', 'i_q', 'u_dc', 'status', 'applied')
COMMAND_FIELDS = ('seq', 'stamp', 'u_d', 'u_q', 'enable')

STATE_LABEL = ','.join(STATE_FIELDS)
COMMAND_LABEL = ','.join(COMMAND_FIELDS)

# Relative names: they resolve in the node's namespace (``-r __ns:=/axis0``), so that
# several drives run side by side; /diagnostics and /clock stay absolute, by convention.
STATE_TOPIC = 'drive/state'
COMMAND_TOPIC = 'drive/command'

S = {name: i for i, name in enumerate(STATE_FIELDS)}
C = {name: i for i, name in enumerate(COMMAND_FIELDS)}

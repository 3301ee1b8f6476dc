"""Layout of the two loop messages between speed_controller and drive_bridge.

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
    status drive status bits (see drive_can.protocol)

Command (speed_controller -> drive_bridge, topic ``/drive/command``):
    seq     seq of the state sample this command answers
    stamp   time the command was computed [s]
    u_d     d-axis voltage [V]
    u_q     q-axis voltage [V]
    enable  1.0 to run the power stage, 0.0 to disable it
"""
STATE_FIELDS = ('seq', 'stamp', 'omega', 'theta', 'i_d', 'i_q', 'u_dc', 'status')
COMMAND_FIELDS = ('seq', 'stamp', 'u_d', 'u_q', 'enable')

STATE_LABEL = ','.join(STATE_FIELDS)
COMMAND_LABEL = ','.join(COMMAND_FIELDS)

STATE_TOPIC = '/drive/state'
COMMAND_TOPIC = '/drive/command'

S = {name: i for i, name in enumerate(STATE_FIELDS)}
C = {name: i for i, name in enumerate(COMMAND_FIELDS)}

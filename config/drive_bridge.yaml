# Parameters of the drive_bridge node (docs/drive_bridge.md), SI units.
# Every value equals its dataclass default (checked by a test);
# regenerate: python -m pmsm_control.nodes.drive_bridge yaml
# Use: ros2 run pmsm_control drive_bridge --ros-args --params-file <this file>
drive_bridge:
  ros__parameters:
    autostart: true  # configure and activate at start-up
    dbc_file: ''  # protocol DBC; empty: the installed config/pmsm_drive.dbc
    node_id: 0  # the drive's CAN node ID (one per axis on a bus): every frame ID is the DBC's + 2 x node_id (docs/can_protocol.md)
    node_id_check: 0.1  # [s] configure listens this long for another controller's DriveCommand on this node ID and refuses to start if it hears one; 0: no check
    diagnostics_period: 1.0  # [s] between /diagnostics reports (and on every change)
    publish_observed: true  # publish /drive/state where the controller takes the samples directly (drive_stack); false: not published there (recorders see no drive samples; the loop is the same). Standalone it is the loop and always published
    interface: socketcan  # python-can interface: socketcan, virtual, remote, ...
    channel: vcan0  # can0/vcan0 (socketcan), ws://127.0.0.1:PORT/ (remote)
    bitrate: 1000000  # [bit/s] (socketcan: set by `ip link`, only checked here)
    command_timeout: 0.01  # [s] without a valid /drive/command before the drive is held disabled
    feedback_timeout: 0.02  # [s] without an inverter sample before the bridge reports a fault and holds the drive disabled
    reconnect_backoff_min: 0.1  # [s] before the first attempt to reopen a failed bus
    reconnect_backoff_max: 2.0  # [s] longest wait between reopen attempts (doubles)
    realtime_priority: 0  # SCHED_FIFO priority of the CAN reader thread, which also runs the composed controller, and of the watchdog thread (1..99, needs root or CAP_SYS_NICE; refused: a warning); 0: normal scheduling
    clear_faults_max_current: 1.0  # [A] ~/clear_faults refuses to reset an overcurrent while the measured |i_dq| is above this

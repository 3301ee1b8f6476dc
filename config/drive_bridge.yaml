# drive_bridge parameters (SI units). Defaults of the node; see docs/drive_bridge.md.
#   ros2 run pmsm_control drive_bridge --ros-args --params-file config/drive_bridge.yaml
drive_bridge:
  ros__parameters:
    autostart: true              # configure and activate at start-up
    interface: socketcan         # python-can interface: socketcan | virtual | remote | ...
    channel: vcan0               # can0 / vcan0; remote: ws://127.0.0.1:PORT/
    bitrate: 1000000             # bit/s (socketcan: set with `ip link`, checked only)
    dbc_file: ""                 # empty: the installed config/pmsm_drive.dbc
    command_timeout: 0.01        # s without a valid /drive/command -> drive held disabled
    feedback_timeout: 0.02       # s without an inverter sample -> fault, drive held disabled
    # (both timeouts: 0.001 .. 60 s; long ones only for lockstep simulation runs)
    reconnect_backoff_min: 0.1   # s before the first reopen of a failed bus
    reconnect_backoff_max: 2.0   # s, longest wait between reopen attempts (doubles)
    diagnostics_period: 1.0      # s between /diagnostics reports (and on every change)
    realtime_priority: 0         # SCHED_FIFO priority of the CAN reader thread (1..99; 0: off)

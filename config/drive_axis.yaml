# Parameters of one real drive (launch/drive.launch.yaml, drive_stack.launch.yaml).
# '/**/NAME' matches the node NAME in any namespace (a bare NAME: the root only).
# The rest are the nodes' defaults (config/drive_bridge.yaml, speed_controller.yaml);
# gains for your motor: `design --motor FILE --period TS` (README).
/**/drive_bridge:
  ros__parameters:
    command_timeout: 0.01
    feedback_timeout: 0.02
/**/speed_controller:
  ros__parameters:
    delay_compensation: true    # most inverters apply each command from the next period

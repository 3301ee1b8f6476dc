# Parameters of one simulated axis (launch/sim.launch.yaml, axes.launch.yaml).
# '/**/NAME' matches the node NAME in any namespace, so one file serves every axis
# (a bare NAME would match the root namespace only). The rest are the nodes' defaults
# (config/motor_sim.yaml, drive_bridge.yaml, speed_controller.yaml).
/**/motor_sim:
  ros__parameters:
    mode: realtime
    apply_at: next_period       # a synchronous drive: each command acts from the next period
/**/drive_bridge:
  ros__parameters:
    autostart: true
/**/speed_controller:
  ros__parameters:
    delay_compensation: true    # the one-step predictor for that period of delay
/**/mcap_recorder:
  ros__parameters:
    chunk_interval: 0.25

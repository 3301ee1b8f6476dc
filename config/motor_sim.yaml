# motor_sim: the simulated inverter (docs/motor_sim.md). SI units.
#   ros2 run pmsm_control motor_sim --ros-args --params-file config/motor_sim.yaml
# The motor itself (R_s, L, Phi, J, B, n_p, V_dc) comes from motor_file (config/motor.yaml).
motor_sim:
  ros__parameters:
    interface: remote              # socketcan on a Linux machine (channel vcan0 or can0)
    channel: ws://127.0.0.1:54701/
    bitrate: 1000000               # bit/s (socketcan: a property of the kernel interface)
    dbc_file: ''                   # '' = the package's config/pmsm_drive.dbc
    motor_file: ''                 # '' = the package's config/motor.yaml
    mode: realtime                 # realtime: 1 kHz deadline clock; lockstep: one period per command
    control_period: 1.0e-3         # s, one feedback sample (DriveFeedbackMotion + Current) per period
    pwm_period: 1.0e-4             # s, 10 kHz: a command takes effect at the next PWM update
    watchdog_timeout: 20.0e-3      # s, ENABLED without a valid command this long -> FAULT (command_timeout); > drive_bridge command_timeout
    i_trip: 15.0                   # A, |i_dq| above this -> FAULT (overcurrent); 1.5 x limits.i_max
    apply_at: next_pwm             # or next_period: every command acts from the next period (one Ts of delay)
    status_period: 0.01            # s, DriveStatus interval (and on every change)
    load_torque: 0.0               # N m, T_L; also /load_torque (std_msgs/Float64)
    plant.R_s_scale: 1.0           # factors on the true plant (the controller keeps nominal)
    plant.L_d_scale: 1.0
    plant.L_q_scale: 1.0
    plant.L_scale: 1.0             # L_d and L_q together (the paper's +/-30 % runs)
    plant.Phi_scale: 1.0
    plant.J_scale: 1.0
    plant.B_scale: 1.0
    lockstep.resend_timeout: 0.1   # s of wall time without an answer before the sample is sent again
    lockstep.max_resends: 5        # then the period runs on the held command (the watchdog counts)
    lockstep.run_until: -1.0       # s, hold before the first sample at or after this time (< 0: never)
    true_state_batch: 50           # rows per /motor_sim/true_state message; 0 = not published
    stats_file: ''                 # JSON with the run's figures, written at exit
    realtime_priority: 0           # SCHED_FIFO priority of the inverter clock thread (1..99; 0: off)

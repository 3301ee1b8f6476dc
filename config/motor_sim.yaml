# Parameters of the motor_sim node (docs/motor_sim.md), SI units.
# Every value equals its dataclass default (checked by a test);
# regenerate: python -m pmsm_control.nodes.motor_sim_params yaml
# Use: ros2 run pmsm_control motor_sim --ros-args --params-file <this file>
motor_sim:
  ros__parameters:
    interface: socketcan  # python-can interface: socketcan, virtual, remote, ... (as drive_bridge's) (read-only)
    channel: vcan0  # CAN channel: vcan0, can0, ws://127.0.0.1:PORT/ (as drive_bridge's) (read-only)
    bitrate: 1000000  # [bit/s] (socketcan: set with ip link) (read-only)
    dbc_file: ''  # DBC file; empty: the package config/pmsm_drive.dbc (read-only)
    node_id: 0  # the inverter's CAN node ID (one per axis on a bus): every frame ID is the DBC's + 2 x node_id (docs/can_protocol.md) (read-only)
    node_id_check: 0.1  # [s] at start, listen this long for another inverter's feedback or status on this node ID and refuse to start if one is heard; 0: no check (read-only)
    motor_file: ''  # motor and limits YAML; empty: the package config/motor.yaml (read-only)
    mode: realtime  # realtime (fixed-rate clock) or lockstep (one period per command) (read-only)
    status_period: 0.01  # [s] DriveStatus interval (also sent on every change); >= control_period (read-only)
    load_torque: 0.0  # [N m] load torque T_L (also settable on /load_torque)
    load_interlock: false  # the load torque acts only while the power stage is ENABLED (a dynamometer interlocked with the drive's ready signal); false: an active load that also drives a coasting rotor (read-only)
    true_state_batch: 50  # rows per /motor_sim/true_state message (0: not published) (read-only)
    stats_file: ''  # JSON file written at exit with the run figures; empty: none (read-only)
    publish_clock: true  # lockstep: publish /clock (rosgraph_msgs/Clock) at t = k Ts, the simulated time that nodes with use_sim_time follow; real time: never (read-only)
    realtime_priority: 0  # SCHED_FIFO priority of the inverter clock thread, 1..99 (needs root or CAP_SYS_NICE; refused: a warning); 0: normal scheduling (read-only)
    control_period: 0.001  # [s] Ts: one feedback sample per period (read-only)
    pwm_period: 0.0001  # [s] PWM update interval (10 kHz switching); must divide control_period (read-only)
    watchdog_timeout: 0.02  # [s] ENABLED with no valid command this long -> FAULT (longer than the bridge's command_timeout) (read-only)
    i_trip: 15.0  # [A] |i_dq| above this -> overcurrent FAULT; keep it equal to the motor file's limits.i_trip (read-only)
    apply_at: next_pwm  # when a command acts: next_pwm (first PWM update after it arrives) or next_period (start of the next control period: exactly one period of delay, a synchronous drive) (read-only)
    latch_miss: 0.0  # probability per period that the update at the period's start misses the enabling commands due then (they act one period later unless superseded; the period repeats the held command); 0: never (read-only)
    latch_miss_seed: 0  # seed of the latch misses (the same seed misses the same periods) (read-only)
    max_command_age: 4  # [periods] an enabling command answering a sample more than this many periods before the newest one does not turn the gates on (its catch voltage was computed from a rotor state that is gone); 0: off. Real-time clock only (read-only)
    plant:
      R_s_scale: 1.0  # factor on the true plant's R_s
      L_d_scale: 1.0  # factor on the true plant's L_d
      L_q_scale: 1.0  # factor on the true plant's L_q
      L_scale: 1.0  # factor on the true plant's L_d and L_q (the paper's +/-30 % runs)
      Phi_scale: 1.0  # factor on the true plant's Phi
      J_scale: 1.0  # factor on the true plant's J
      B_scale: 1.0  # factor on the true plant's B
    lockstep:
      resend_timeout: 0.1  # [s] wall time before a sample is sent again (read-only)
      max_resends: 5  # resends before a period runs without an answer (read-only)
      run_until: -1.0  # [s] hold point: sample k is sent only while k Ts < run_until (negative: none); real time: the clock starts and stops there; also on /motor_sim/run_until
    drive:
      profile: ideal  # drive profile: a name of config/drives/ (ideal, servo_2500, ...) or a YAML file (read-only)

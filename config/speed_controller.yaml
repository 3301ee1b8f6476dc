# Parameters of the speed_controller node (docs/speed_controller.md), SI units.
# Every value equals its dataclass default (checked by a test);
# regenerate: python -m pmsm_control.control.speed_controller_params yaml
# Use: ros2 run pmsm_control speed_controller --ros-args --params-file <this file>
speed_controller:
  ros__parameters:
    controller: bntsmc_ftdo  # active law: one of pi, bc_ndo, ntsmc_do, bntsmc, bntsmc_ftdo
    control_period: 0.001  # [s] Ts: period of the /drive/state samples (read-only)
    state_timeout: 0.02  # [s] no state this long -> zero command, enable=0
    speed_limit: 125.0  # [rad/s] largest |setpoint|; larger ones are clamped
    transfer_tau: 0.02  # [s] decay time of the bumpless-transfer offset (0: none)
    observed_batch: 50  # [samples] rows per message of ~/observed (seq, stamp, shaped reference, speed, i_d, i_q, d1_hat, u_d, u_q of every sample it answered: what /speed, /iq, /id, /d1_hat carry, at 1/observed_batch of their message rate, so that a subscriber in another process costs the loop little); 0: not published
    publish_observed: true  # publish /speed, /iq, /id, /d1_hat per sample and, composed with the bridge (drive_stack), /drive/command for observers; false: not published (recorders see none of them; the loop is the same)
    delay_compensation: auto  # one-step predictor (control/delay.py): auto (where the drive's reports of the command it applied show one period of delay), true (always: a drive that applies each command from the next period), false (never)
    max_command_lag: 0  # [periods] the drive reports the command it applied: when it lags the sample it answered by more than this in 3 samples in a row, answer enable=0 until 3 samples in a row report it back within (the loop's dead time is then beyond what the predictor compensates); 0: off
    joint_name: motor  # the rotor's name in /joint_states (sensor_msgs/JointState: unwrapped mechanical angle, speed, estimated torque; control/joint_state.py)
    motor:
      R_s: 0.92  # stator phase resistance [Ohm]
      L_d: 0.003325  # d-axis inductance [H]
      L_q: 0.003325  # q-axis inductance [H]
      Phi: 0.32  # permanent-magnet flux linkage [Wb]
      J: 0.0027  # rotor + load inertia [kg m^2]
      B: 0.0005  # viscous friction [N m s/rad]; not in the paper (docs/paper_notes.md)
      n_p: 4  # pole pairs (read-only)
    limits:
      V_dc: 311.0  # [V] DC-link voltage; the voltage command is limited to |u_dq| <= V_dc/sqrt(3)
      i_max: 10.0  # [A] current limit of the drive (peak i_q); every law keeps i_q inside it
      i_trip: 15.0  # [A] overcurrent trip level of the drive, > i_max (a run above it has status tripped); the node does not act on it
    shaper:
      tau: 0.03  # s, time constant of each of the three lags (0: no shaping)
    pi:
      speed_kp: 0.169  # A/(rad/s), speed PI (paper: 0.04 A per r/min = 0.382)
      speed_ki: 3.38  # A/(rad/s)/s (paper: 0.5 A per r/min per s = 4.77)
      speed_period: 0.001  # s, speed-loop sample period, a multiple of Ts (paper: 10 ms)
      current_kp: 2.66  # V/A, both current PIs (paper: 9)
      current_ki: 736.0  # V/(A s), both current PIs (paper: 100)
      decoupling: true  # dq decoupling + back-EMF feedforward
    bc_ndo:
      c1: 80.0  # 1/s, speed error e1 (speed-loop bandwidth)
      c2: 800.0  # 1/s, x2 = a i_q error e2 (current-loop bandwidth)
      c3: 800.0  # 1/s, d-axis current error (current-loop bandwidth)
      l: 240.0  # 1/s, load NDO bandwidth (disturbance-observer bandwidth)
      l2: 267.0  # 1/s, q-axis NDO bandwidth (electrical model error)
    ntsmc_do:
      beta: 33.6  # surface s = x1 + e1^(p/q)/beta: beta in (rad/s)^(p/q) per rad
      p: 7  # odd, 1 < p/q < 2
      q: 5  # odd
      eta: 948.0  # rad/s^2, switching gain (covers the observer error)
      phi: 0.593  # rad, boundary layer of sat(s/phi) (0: sgn)
      l: 240.0  # 1/s, observer bandwidth
      speed_period: 0.001  # s, speed-loop period (multiple of Ts)
      current_kp: 2.66  # V/A, current PIs (as the PI cascade)
      current_ki: 736.0  # V/(A s)
      decoupling: true  # dq decoupling feedforward in the current PIs
    bntsmc:
      c1: 80.0  # 1/s, backstepping gain, x2* = x1*' - d1 - c1 e1 (paper: 500)
      beta1: 13.5  # surface s1 = e2 + beta1 int e2^(p1/q1), eq. (8) (paper: 2)
      p1: 7  # numerator of the exponent p1/q1 of the terminal sliding surface (dimensionless, odd, 1 < p1/q1 < 2)
      q1: 5  # denominator of the exponent p1/q1 of the terminal sliding surface (dimensionless, odd, 1 < p1/q1 < 2)
      k1: 25600.0  # rad/s^3, reaching law s1' = -k1 sgn(s1) - k2 s1, eq. (12) (paper: 10)
      k2: 800.0  # 1/s (paper: 1200)
      beta2: 159.0  # surface s2 = e3 + beta2 int e3^(p2/q2), eq. (15) (paper: 10)
      p2: 7  # numerator of the exponent p2/q2 of the terminal sliding surface (dimensionless, odd, 1 < p2/q2 < 2)
      q2: 5  # denominator of the exponent p2/q2 of the terminal sliding surface (dimensionless, odd, 1 < p2/q2 < 2)
      k3: 54.0  # A/s, reaching law s2' = -k3 sgn(s2) - k4 s2, eq. (16) (paper: 50)
      k4: 800.0  # 1/s (paper: 1800)
    ftdo:
      lambda0: 50.0  # - , gain of the z0 (speed) channel
      lambda1: 50.0  # - , gain of the z1 (d1) channel
      lambda2: 50.0  # - , gain of the z2 (d1') channel
      L1: 640.0  # rad/s^3, Lipschitz constant assumed for d1' (eq. 23) (paper: 20)

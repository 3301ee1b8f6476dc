# Short scenarios for the closed loop of the real nodes (closed_loop, `make demo`) and
# its acceptance test. Format: docs/DESIGN.md. SI: rad/s (mechanical), N m, s.
# The control period is the CAN loop's 1 ms (the paper's offline runs use 0.1 ms):
# one DriveFeedback pair and one DriveCommand per period at 1 Mbit/s.
defaults:
  control_period: 1.0e-3
  duration: 1.6
scenarios:
  - name: load_step_600
    description: start to 600 r/min, 3 N m load applied at 0.6 s and removed at 1.1 s
    speed_ref: [[0.0, 62.831853]]          # 600 r/min
    load_torque: [[0.0, 0.0], [0.6, 3.0], [1.1, 0.0]]
  - name: load_step_300
    description: start to 300 r/min, 1.5 N m load applied at 0.4 s and removed at 1.2 s (the second axis of --axes 2)
    speed_ref: [[0.0, 31.415927]]          # 300 r/min
    load_torque: [[0.0, 0.0], [0.4, 1.5], [1.2, 0.0]]
  - name: load_step_600_delayed
    description: load_step_600 with one period of computation delay (a synchronous drive; the controller's one-step predictor on)
    computation_delay: 1
    speed_ref: [[0.0, 62.831853]]
    load_torque: [[0.0, 0.0], [0.6, 3.0], [1.1, 0.0]]
  - name: step_600
    description: start to 600 r/min under 0.5 N m
    duration: 1.0
    speed_ref: [[0.0, 62.831853]]
    load_torque: [[0.0, 0.5]]
  - name: reverse_600
    description: 600 r/min, then reversal to -600 r/min at 0.6 s, under 0.5 N m
    duration: 1.4
    speed_ref: [[0.0, 62.831853], [0.6, -62.831853]]
    load_torque: [[0.0, 0.5]]
  - name: flux_plus30_600
    description: start to 600 r/min with the true rotor flux 30 % above nominal, 1 N m step at 0.6 s
    speed_ref: [[0.0, 62.831853]]
    load_torque: [[0.0, 0.5], [0.6, 1.5]]
    plant: {Phi: 1.3}
  - name: gain_change_600
    description: 600 r/min, 2 N m from 0.4 s; at 0.7 s, under load, bntsmc.c1 80 -> 40 and ftdo.L1 640 -> 160 set on the running controller (one atomic set, bumpless); 3 N m at 1.0 s
    duration: 1.4
    speed_ref: [[0.0, 62.831853]]
    load_torque: [[0.0, 0.5], [0.4, 2.0], [1.0, 3.0]]
    parameters: [[0.7, {bntsmc.c1: 40.0, ftdo.L1: 160.0}]]

# A drive with one period of computation delay (docs/control.md, "Computation delay"):
# the command computed from the sample at t_k acts over [t_k+1, t_k+2), as on a real
# inverter. 1 ms period, the speed_controller's default. Compare
#   experiment --scenarios config/scenarios/delay.yaml --controllers bntsmc_ftdo,bc_ndo
#   experiment --scenarios config/scenarios/delay.yaml --controllers bntsmc_ftdo,bc_ndo --delay-compensation
# (without the predictor both laws lose the loop at the paper's gains). SI units.
defaults:
  control_period: 1.0e-3
  duration: 1.2
  computation_delay: 1
scenarios:
  - name: delayed_load_600
    description: 600 r/min under 0.5 N m, +1 N m at 0.6 s, removed at 0.9 s, one period of delay
    speed_ref: [[0.0, 62.831853]]
    load_torque: [[0.0, 0.5], [0.6, 1.5], [0.9, 0.5]]
  - name: delayed_flux_minus30_600
    description: as delayed_load_600 with the true rotor flux 30 % below nominal
    speed_ref: [[0.0, 62.831853]]
    load_torque: [[0.0, 0.5], [0.6, 1.5], [0.9, 0.5]]
    plant: {Phi: 0.7}
  - name: delayed_inductance_plus30_600
    description: as delayed_load_600 with the true L_d, L_q 30 % above nominal
    speed_ref: [[0.0, 62.831853]]
    load_torque: [[0.0, 0.5], [0.6, 1.5], [0.9, 0.5]]
    plant: {L: 1.3}
  - name: delayed_reverse_600
    description: 600 r/min, reversal to -600 r/min at 0.6 s, under 0.5 N m, one period of delay
    speed_ref: [[0.0, 62.831853], [0.6, -62.831853]]
    load_torque: [[0.0, 0.5]]

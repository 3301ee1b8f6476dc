# Gains of the five controllers, one section each (SI units). The same section names
# are the ROS parameter prefixes of speed_controller (e.g. bntsmc.c1).
# Paper defaults (NOTES.md, "Gains used in the experiments").

# Reference shaper shared by every controller: omega*, d omega*/dt, d^2 omega*/dt^2.
shaper:
  tau: 0.03            # s, time constant of the critically damped 3rd-order prefilter

# BNTSMC, eqs. (5)-(18): q axis (backstepping + NTSM surface s1) and d axis (s2).
bntsmc:
  c1: 500.0            # 1/s, backstepping gain on e1 = omega - omega*
  beta1: 2.0           # surface s1 = e2 + beta1 * int e2^(p1/q1), eq. (8)
  p1: 7
  q1: 5
  k1: 10.0             # reaching law ds1/dt = -k1 sgn(s1) - k2 s1, eq. (12)
  k2: 1200.0
  beta2: 10.0          # surface s2 = e3 + beta2 * int e3^(p2/q2), eq. (15)
  p2: 7
  q2: 5
  k3: 50.0             # reaching law ds2/dt = -k3 sgn(s2) - k4 s2, eq. (16)
  k4: 1800.0

# FTDO, eq. (20): estimates d1 (z1) and its derivative (z2).
ftdo:
  lambda0: 50.0
  lambda1: 50.0
  lambda2: 50.0
  L1: 20.0             # Lipschitz constant of d(d1)/dt

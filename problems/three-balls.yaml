# A plausible N = 3 rig: the paper's magnet and servo with a third yoke leg and a mid-size ball.
# The force constants are chosen so that the three equilibrium gaps at θ0 = 40° differ widely
# (effective gaps Δd + d = 4.25, 3.0 and 6.0 mm, so a_j = 2g/(Δd + d) = 4617, 6540, 3270 1/s²).
# Balls with equal gaps could not be told apart by one input (uncontrollable); with gaps as close
# as the paper's (4.25, 3.59, 3.88 mm) the stabilising gains run into the millions of rad/m.
name: three-balls
gravity_m_s2: 9.81
balls:
  - name: small
    mass_kg: 0.0597
    force_constant_N_m2: 2.56e-5
    gap_compensation_m: 2.0e-3
    gap_m: 2.25e-3
  - name: large
    mass_kg: 0.1325
    force_constant_N_m2: 2.831e-5
    gap_compensation_m: 1.5e-3
    gap_m: 1.5e-3
  - name: medium
    mass_kg: 0.095
    force_constant_N_m2: 8.12e-5
    gap_compensation_m: 3.0e-3
    gap_m: 3.0e-3
magnet:
  theta0_deg: 40
  angle_range_deg: [0, 90]
servo:
  inertia_kg_m2: 6.3e-4
  kp3_N_m_per_rad: 47.56
  kd3_N_m_s_per_rad: 0.29
  derivative_on: error
  max_speed_rpm: 180
sensor:
  range_m: [0.0, 3.5e-3]
  resolution_m: 2.0e-6
controller:
  sample_time_s: 1.0e-4         # as for sun2018.yaml
  derivative_filter_s: 5.0e-3   # see sun2018.yaml: quantisation noise through kd
  computation_delay_samples: 1
uncertainty:
  mass_rel: 0.01
  force_constant_rel: 0.05
  gap_compensation_rel: 0.05
  theta0_rel: 0.01
tuning:
  model: full
  min_damping: 0.3
  # No S bound: with one angle for three balls the static sensitivity cannot go below ~400 on
  # the full model (tuner tune --max-static-sensitivity 20 reports the best it reached), so the
  # 2 µm quantisation alone moves the balls by ~1 mm and every design found so far fails the
  # nonlinear check (tuner tune exits 3 with the simulation's reason). The rig is controllable
  # and its linear loop can be tuned; a PD loop with this sensor cannot hold it.
  kp_bound_rad_per_m: 5.0e5
  kd_bound_rad_s_per_m: 1.0e4

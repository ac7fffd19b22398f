# A plausible N = 3 rig: the paper's magnet and servo with a third yoke leg and a mid-size ball.
# The force constants are chosen so that the three equilibrium gaps at θ0 = 40° differ
# (effective gaps 4.25, 3.59 and 3.88 mm): balls with equal gaps could not be told apart by
# one input, and the rig would be uncontrollable.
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
    force_constant_N_m2: 4.06e-5
    gap_compensation_m: 1.8e-3
    gap_m: 1.79e-3
  - name: medium
    mass_kg: 0.095
    force_constant_N_m2: 3.4e-5
    gap_compensation_m: 1.9e-3
    gap_m: 1.98e-3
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
  kp_bound_rad_per_m: 5.0e5
  kd_bound_rad_s_per_m: 1.0e4

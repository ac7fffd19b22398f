# Calibrated by `tuner calibrate problems/sun2018.yaml results/rig-as-built/liftoff-10gaps-0.001deg-0.2um.yaml --out results/rig-as-built/sun2018-calibrated-10gaps-0.001deg-0.2um.yaml --force` (tuner 0.1.0) from problems/sun2018.yaml: force constants and gap
# compensations fitted to the data file's equilibrium points; the uncertainty box is 3
# standard uncertainties of the fit in the force constants and the equilibrium gaps at theta0 (the
# gap compensations follow from them), the masses' tolerance as stated; the magnet's offset against the servo fitted (magnet.offset_deg) and theta0_rel its
# 3 standard uncertainties (at most the original file's tolerance).
# The comments of the original file are not kept.
name: sun2018
gravity_m_s2: 9.81
balls:
- name: left
  mass_kg: 0.0597
  force_constant_N_m2: 2.5678592922318916e-05
  gap_compensation_m: 0.0019709774091409555
  gap_m: 0.0022
  damping_N_s_per_m: 0.0
- name: right
  mass_kg: 0.1325
  force_constant_N_m2: 3.996752984592976e-05
  gap_compensation_m: 0.0018526592735576448
  gap_m: 0.0018
  damping_N_s_per_m: 0.0
magnet:
  theta0_deg: 40
  angle_range_deg:
  - 0
  - 90
  offset_deg: 0.3261639840860081
servo:
  inertia_kg_m2: 0.00063
  kp3_N_m_per_rad: 47.56
  kd3_N_m_s_per_rad: 0.29
  derivative_on: error
  max_speed_rpm: 180
  angle_limits_deg:
  - 0
  - 90
sensor:
  range_m:
  - 0.0
  - 0.0035
  resolution_m: 2.0e-06
controller:
  sample_time_s: 0.0001
  derivative_filter_s: 0.005
  computation_delay_samples: 1
  reference_filter_s: 0.02
uncertainty:
  mass_rel: 0.001
  force_constant_rel: 0.00201470940889162
  equilibrium_gap_rel: 0.00014398352702933004
  theta0_rel: 0.0011096352804333012
tuning:
  model: discrete
  objective: survive
  min_damping: 0.2
  kp_bound_rad_per_m: 200000.0
  kd_bound_rad_s_per_m: 4000.0
  time_limit_s: 900
  disturbances:
  - kind: sensor
    ball: each
    magnitude_m: 1.0e-05
  - kind: reference
    ball: each
    magnitude_m: 1.0e-05
  max_rest_jitter_m: 0.00015
rig_units:
  sensor_V_per_m: 2857.0
  angle_command: deg

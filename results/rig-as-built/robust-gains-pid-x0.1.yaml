# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, ki in rad/(m*s), derivative filter and reference prefilter time constants in s
format: tuner-gains/3
rig: sun2018
gains:
  left: {kp_rad_per_m: -2803.459877, kd_rad_s_per_m: -29.671095, ki_rad_per_m_s: -99.85595303}
  right: {kp_rad_per_m: 3538.758362, kd_rad_s_per_m: 32.86474652, ki_rad_per_m_s: -102.7820993}
derivative_filter_s: 0.003940863917
reference_filter_s: 0.02

# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, ki in rad/(m*s), derivative filter and reference prefilter time constants in s
format: tuner-gains/3
rig: sun2018
gains:
  left: {kp_rad_per_m: -2817.567512, kd_rad_s_per_m: -27.80412091, ki_rad_per_m_s: -92.22301754}
  right: {kp_rad_per_m: 3556.902299, kd_rad_s_per_m: 30.93255385, ki_rad_per_m_s: -95.7303426}
derivative_filter_s: 0.004073917251
reference_filter_s: 0.02

# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, ki in rad/(m*s), derivative filter and reference prefilter time constants in s
format: tuner-gains/3
rig: sun2018
gains:
  left: {kp_rad_per_m: -2834.593081, kd_rad_s_per_m: -28.65962083, ki_rad_per_m_s: -98.13177263}
  right: {kp_rad_per_m: 3581.847338, kd_rad_s_per_m: 31.76646429, ki_rad_per_m_s: -95.23102403}
derivative_filter_s: 0.003728516349
reference_filter_s: 0.02

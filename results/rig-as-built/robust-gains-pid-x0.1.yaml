# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, ki in rad/(m*s), derivative filter and reference prefilter time constants in s
format: tuner-gains/3
rig: sun2018
gains:
  left: {kp_rad_per_m: -2838.236881, kd_rad_s_per_m: -29.40149266, ki_rad_per_m_s: -99.20437598}
  right: {kp_rad_per_m: 3588.953053, kd_rad_s_per_m: 32.5876937, ki_rad_per_m_s: -105.4048109}
derivative_filter_s: 0.003730961415
reference_filter_s: 0.02

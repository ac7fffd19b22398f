# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, ki in rad/(m*s), derivative filter and reference prefilter time constants in s
format: tuner-gains/3
rig: sun2018
gains:
  left: {kp_rad_per_m: -2786.360709, kd_rad_s_per_m: -28.93179595, ki_rad_per_m_s: -98.72949577}
  right: {kp_rad_per_m: 3515.558179, kd_rad_s_per_m: 32.02364486, ki_rad_per_m_s: -98.56245959}
derivative_filter_s: 0.003760520678
reference_filter_s: 0.02

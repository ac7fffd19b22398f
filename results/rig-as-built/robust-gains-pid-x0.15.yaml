# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, ki in rad/(m*s), derivative filter and reference prefilter time constants in s
format: tuner-gains/3
rig: sun2018
gains:
  left: {kp_rad_per_m: -2813.098516, kd_rad_s_per_m: -29.80485208, ki_rad_per_m_s: -89.89656384}
  right: {kp_rad_per_m: 3545.453227, kd_rad_s_per_m: 33.11970585, ki_rad_per_m_s: -105.3527892}
derivative_filter_s: 0.004252789396
reference_filter_s: 0.02

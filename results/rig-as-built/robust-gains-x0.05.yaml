# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -3194.084653, kd_rad_s_per_m: -29.57259814}
  right: {kp_rad_per_m: 3981.385603, kd_rad_s_per_m: 32.97387427}
derivative_filter_s: 0.003569293069
reference_filter_s: 0.02

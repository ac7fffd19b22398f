# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -3273.7924185526995, kd_rad_s_per_m: -33.653578477030514}
  right: {kp_rad_per_m: 4011.497874957671, kd_rad_s_per_m: 36.824247829617846}
derivative_filter_s: 0.005
reference_filter_s: 0.02

# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -3519.085297, kd_rad_s_per_m: -35.80658331}
  right: {kp_rad_per_m: 4324.54143, kd_rad_s_per_m: 39.65512699}
derivative_filter_s: 0.003482179252
reference_filter_s: 0.02

# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -3407.312114, kd_rad_s_per_m: -32.18385829}
  right: {kp_rad_per_m: 4196.810648, kd_rad_s_per_m: 35.663006}
derivative_filter_s: 0.003711167176
reference_filter_s: 0.02

# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -2183.4245341004116, kd_rad_s_per_m: -27.56018397063168}
  right: {kp_rad_per_m: 2801.004423569035, kd_rad_s_per_m: 31.451017464894072}
derivative_filter_s: 0.005
reference_filter_s: 0.02

# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -3372.3914980600252, kd_rad_s_per_m: -36.99850591317099}
  right: {kp_rad_per_m: 4125.442808244984, kd_rad_s_per_m: 40.19103897943386}
derivative_filter_s: 0.005
reference_filter_s: 0.02

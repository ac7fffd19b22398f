# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -3357.615554, kd_rad_s_per_m: -32.97499992}
  right: {kp_rad_per_m: 4168.857786, kd_rad_s_per_m: 36.77659386}
derivative_filter_s: 0.00333613833
reference_filter_s: 0.02

# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -3255.610278, kd_rad_s_per_m: -29.52484046}
  right: {kp_rad_per_m: 4048.720012, kd_rad_s_per_m: 32.9615799}
derivative_filter_s: 0.003404185357
reference_filter_s: 0.02

# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -138173.66776125162, kd_rad_s_per_m: -1806.9948597163832}
  right: {kp_rad_per_m: 148868.76503513413, kd_rad_s_per_m: 1841.2086203997828}
derivative_filter_s: 0.005
reference_filter_s: 0.02

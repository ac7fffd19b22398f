# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -24859.654560908413, kd_rad_s_per_m: -345.9587061892993}
  right: {kp_rad_per_m: 27405.087032330986, kd_rad_s_per_m: 358.55469841346104}
derivative_filter_s: 0.005
reference_filter_s: 0.02

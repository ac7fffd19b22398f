# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -4741.35388978529, kd_rad_s_per_m: -48.98828893826803}
  right: {kp_rad_per_m: 5658.296390688169, kd_rad_s_per_m: 53.28225386427138}
derivative_filter_s: 0.005
reference_filter_s: 0.02

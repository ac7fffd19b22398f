# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -3172.1286, kd_rad_s_per_m: -29.61955195}
  right: {kp_rad_per_m: 3956.004087, kd_rad_s_per_m: 32.975727}
derivative_filter_s: 0.003616200967
reference_filter_s: 0.02
